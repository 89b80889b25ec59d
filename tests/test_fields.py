import numpy as np
import pytest

from fieldscout.fields import discretise, from_table


def write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_quantile_classes_from_a_small_count_table(tmp_path):
    lines = ["row,col,count"] + [f"{r},{c},{v}" for (r, c), v in
                                  zip([(r, c) for r in (1, 2) for c in (1, 2, 3, 4)], [0, 0, 1, 3, 5, 8, 13, 40],
                                      strict=True)]
    truth = from_table(write(tmp_path, "\n".join(lines)), classes=4)
    assert truth.shape == (2, 4) and truth.dtype == np.int8
    assert truth.tolist() == [[0, 0, 1, 1], [2, 2, 3, 3]]


def test_tsv_thresholds_and_other_column_names(tmp_path):
    text = "y\tx\tcover\n0\t0\t0.0\n0\t1\t0.3\n1\t0\t0.6\n1\t1\t0.95\n"
    truth = from_table(write(tmp_path, text, "t.tsv"), row_col=("y", "x"), value="cover", classes=3,
                       thresholds=[0.25, 0.75])
    assert truth.tolist() == [[0, 1], [1, 2]]


def test_ties_stay_in_one_class():
    v = np.array([0, 0, 0, 0, 0, 0, 2, 9])
    assert discretise(v, 4).tolist()[:6] == [0] * 6


@pytest.mark.parametrize(
    ("text", "kwargs", "needle"),
    [("row,col,count\n1,1,2\n", {"value": "cover"}, "no column 'cover'"),
     ("row,col,count\n1,1,x\n", {}, "must be numbers"),
     ("row,col,count\n1,1,2\n1,1,3\n", {}, "more than once"),
     ("row,col,count\n1,1,2\n2,2,3\n", {}, "missing"),
     ("row,col,count\n", {}, "no data rows"),
     ("row,col,count\n1,1,2\n1,2,3\n", {"classes": 2, "thresholds": [1, 2]}, "thresholds")],
)
def test_bad_tables_name_the_fault(tmp_path, text, kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        from_table(write(tmp_path, text), **kwargs)


def test_import_table_cli_then_mission(tmp_path):
    import subprocess
    import sys

    rng = np.random.default_rng(0)
    lines = ["row,col,count"] + [f"{r},{c},{int(rng.poisson(3 + r))}" for r in range(1, 9) for c in range(1, 11)]
    write(tmp_path, "\n".join(lines), "larvae.csv")
    run = [sys.executable, "-m", "fieldscout.cli"]
    out = subprocess.run([*run, "import-table", "larvae.csv", "--out", "larvae.npy"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert np.load(tmp_path / "larvae.npy").shape == (1, 8, 10)
    flown = subprocess.run([*run, "mission", "--truth", "larvae.npy", "--budget", "300", "--out", "m"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=300)
    assert flown.returncode == 0, flown.stderr
    bad = subprocess.run([*run, "import-table", "larvae.csv", "--value", "cover"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "no column 'cover'" in bad.stderr
