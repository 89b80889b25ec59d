import doctest
import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import fieldscout.fields as fields
from fieldscout.errors import InputError
from fieldscout.fields import (
    ClassRule,
    TruthFields,
    builtin,
    class_rule,
    discretise,
    from_table,
    import_table,
    load_truth,
    read_table,
    save_truth,
)


def write(tmp_path, text, name="t.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def grid_table(values, sep=",", header=("row", "col", "count")):
    """A row/col/value table of the 2-D ``values`` (None: NA)."""
    lines = [sep.join(header)]
    for r, row in enumerate(values, start=1):
        for c, v in enumerate(row, start=1):
            lines.append(sep.join([str(r), str(c), "NA" if v is None else str(v)]))
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- class rules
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


def test_zero_heavy_counts_get_zero_as_its_own_class():
    # 74 % zeros: plain quantile cuts put three cut points on zero (the old bug: classes 0 and 3 only)
    rng = np.random.default_rng(1)
    v = np.where(rng.random(1000) < 0.74, 0, rng.poisson(4, 1000) + 1)
    rule = class_rule(v, 4)
    assert rule.kind == "zero-aware" and rule.cuts[0] == 1
    classes = rule.apply(v)
    assert np.array_equal(classes == 0, v == 0)
    shares = np.bincount(classes, minlength=4)[1:] / (v > 0).sum()
    assert np.all((shares > 0.15) & (shares < 0.5)), shares  # as near 1/3 each as the ties allow
    assert rule.describe().startswith("zero-aware: 0 | 1")


def test_quantiles_keep_ties_together_and_fill_every_class():
    v = np.array([0] * 30 + [1] * 30 + [2] * 25 + [3, 4, 5, 6, 7] * 3)
    rule = class_rule(v, 4, rule="quantiles")
    classes = rule.apply(v)
    assert set(np.unique(classes)) == {0, 1, 2, 3}
    for value in np.unique(v):  # a value never straddles two classes
        assert len(np.unique(classes[v == value])) == 1


def test_ties_stay_in_one_class():
    v = np.array([0, 0, 0, 0, 0, 0, 2, 9])
    assert discretise(v, 3).tolist() == [0, 0, 0, 0, 0, 0, 1, 2]


def test_nan_is_unknown_and_ignored_by_the_fit():
    v = np.array([0, 1, np.nan, 2, 3, np.nan])
    assert discretise(v, 2, thresholds=[2]).tolist() == [0, 0, -1, 1, 1, -1]


@pytest.mark.parametrize(
    ("values", "kwargs", "needle"),
    [([0, 1, 2], {"classes": 1}, "from 2 to 32"),
     ([0, 1, 2], {"classes": 200}, "from 2 to 32"),
     ([0, 1, 2], {"classes": True}, "from 2 to 32"),
     ([0, 0, 1, 1], {"classes": 4, "rule": "quantiles"}, "only 2 distinct values"),
     ([-1, 0, 0, 3], {"classes": 3, "rule": "zero-aware"}, "values >= 0"),
     ([1, 2, 3], {"classes": 3, "rule": "zero-aware"}, "needs some zero"),
     ([0, 0, 0], {"classes": 3}, "every value is zero"),
     ([np.nan, np.nan], {"classes": 2}, "no surveyed value"),
     ([0, np.inf], {"classes": 2}, "finite"),
     ([0, 1], {"classes": 3, "thresholds": [2, 1]}, "increase strictly"),
     ([0, 1], {"classes": 3, "thresholds": [1]}, "need 2 thresholds"),
     ([0, 1], {"classes": 2, "rule": "median"}, "unknown class rule")],
)
def test_bad_class_requests_name_the_fault(values, kwargs, needle):
    with pytest.raises(InputError, match=needle):
        class_rule(values, **kwargs)


def test_class_rule_round_trips_and_reads_well():
    rule = ClassRule("thresholds", (1, 2, 4), 4, lowest=0)
    assert ClassRule.from_dict(rule.to_dict()) == rule
    assert rule.labels() == ("0", "1", "2-3", "4+")
    assert ClassRule("quantiles", (0.25, 0.5), 3, lowest=0.0).labels() == ("[0, 0.25)", "[0.25, 0.5)", ">= 0.5")
    assert ClassRule("thresholds", (-1, 0, 3), 4, lowest=-3.0).labels() == ("-3 to -2", "-1", "0-2", "3+")
    with pytest.raises(InputError, match="malformed"):
        ClassRule.from_dict({"kind": "quantiles"})


def test_doctests_of_the_fields_package():
    for module in (fields.classes, fields.truth, fields.shipped):
        failed, _ = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert failed == 0, module.__name__


# ----------------------------------------------------------------------------- reading tables
def test_semicolon_csv_with_decimal_commas(tmp_path):
    text = "row;col;cover\n1;1;0,5\n1;2;1,25\n2;1;0\n2;2;3\n"
    t = import_table(write(tmp_path, text), value="cover", classes=2, thresholds=[1])
    assert t.provenance["delimiter"] == ";"
    assert t.values[0].tolist() == [[0.5, 1.25], [0.0, 3.0]]
    assert t.classes[0].tolist() == [[0, 1], [0, 1]]


def test_whitespace_table_with_a_space_in_the_tab_header(tmp_path):
    # agridat's cullis.earlygen: "gen row<TAB>col..." then tab-separated rows
    text = "gen row\tcol\tweed\nKite\t1\t1\t0\nEno1\t1\t2\t2\nEno2\t2\t1\t1\nKite\t2\t2\t3\n"
    t = import_table(write(tmp_path, text, "e.txt"), value="weed", classes=4, thresholds=[1, 2, 3])
    assert t.provenance["delimiter"] == "whitespace"
    assert t.classes[0].tolist() == [[0, 2], [1, 3]]


def test_r_write_table_output_with_quoted_names_and_row_names(tmp_path):
    text = ('"row" "col" "count" "field"\n"1" 1 1 0 "F 1"\n"2" 1 2 4 "F 1"\n'
            '"3" 2 1 NA "F 1"\n"4" 2 2 7 "F 1"\n')
    t = import_table(write(tmp_path, text, "r.txt"), classes=2, thresholds=[1])
    assert t.provenance["row_names_dropped"] and t.provenance["delimiter"] == "whitespace"
    assert t.mask[0].tolist() == [[True, True], [False, True]]
    assert t.classes[0].tolist() == [[0, 1], [-1, 1]]


def test_explicit_delimiter_and_quoted_csv(tmp_path):
    text = 'row|col|name|count\n1|1|"a|b"|2\n1|2|c|5\n'
    tab = read_table(write(tmp_path, text), "|")
    assert tab.names == ("row", "col", "name", "count") and tab.rows[0] == ["1", "1", "a|b", "2"]
    text = 'row,col,"weed, score"\n1,1,"2"\n1,2,"3"\n'
    t = import_table(write(tmp_path, text), value="weed, score", classes=2, thresholds=[3])
    assert t.classes[0].tolist() == [[0, 1]]


def test_na_empty_and_dot_are_not_surveyed_and_missing_plots_too(tmp_path):
    text = "row,col,count\n1,1,0\n1,2,\n1,3,.\n2,1,NA\n2,2,5\n2,3,9\n3,3,1\n"
    t = import_table(write(tmp_path, text), classes=3)
    assert t.shape == (3, 3)
    assert t.mask[0].tolist() == [[True, False, False], [False, True, True], [False, False, True]]
    assert t.n_unknown == 5 and t.provenance["not_surveyed"] == 3 and t.provenance["unknown_plots"] == 5
    assert np.isnan(t.values[0][~t.mask[0]]).all()
    extra = import_table(write(tmp_path, "row,col,count\n1,1,0\n1,2,-99\n1,3,4\n"), classes=2, na_values=["-99"])
    assert extra.mask[0].tolist() == [[True, False, True]]


def test_where_filters_fields_and_dates(tmp_path):
    rows = ["field,year,row,col,count"]
    for f, year, base in (("F1", "1990", 0), ("F2", "1990", 10), ("F1", "1991", 20)):
        rows += [f"{f},{year},{r},{c},{base + r + c}" for r in (1, 2) for c in (1, 2)]
    p = write(tmp_path, "\n".join(rows))
    t = import_table(p, classes=2, thresholds=[15], where={"field": "F1", "year": "1990.0"})
    assert t.values[0].tolist() == [[2, 3], [3, 4]] and t.provenance["where"] == ["field=F1", "year=1990.0"]
    assert (t.provenance["records"], t.provenance["kept"]) == (12, 4)  # read, then kept
    both = import_table(p, classes=2, thresholds=[15], where={"field": ["F2"], "year": ["1990", "1991"]})
    assert both.values[0].tolist() == [[12, 13], [13, 14]]
    with pytest.raises(InputError, match=r"no row has field = F9 .*values of field: F1, F2"):
        import_table(p, where={"field": "F9"})
    with pytest.raises(InputError, match=r"more than once .*--where"):
        import_table(p)
    with pytest.raises(InputError, match="no --where column 'plot'"):
        import_table(p, where={"plot": "3"})


def test_map_turns_categories_into_numbers(tmp_path):
    text = "row,col,present\n1,1,Y\n1,2,N\n2,1,N\n2,2,?\n"
    t = import_table(write(tmp_path, text), value="present", classes=2, thresholds=[1],
                     value_map={"Y": 1, "N": 0, "?": np.nan})
    assert t.classes[0].tolist() == [[1, 0], [0, -1]]
    with pytest.raises(InputError, match=r"line 2: value column 'present' holds 'Y'.*--map"):
        import_table(write(tmp_path, text), value="present")


def test_xy_samples_binned_by_mean_with_unsampled_cells_unknown(tmp_path):
    text = "x,y,count\n0.5,0.2,2\n1.0,1.0,4\n7.1,0.3,9\n0.2,6.5,1\n"
    t = import_table(write(tmp_path, text), xy=("x", "y"), cell=3, classes=2, thresholds=[3])
    assert t.shape == (3, 3)
    assert t.values[0][0, 0] == 3.0  # two samples in the first cell: their mean
    assert t.mask[0].tolist() == [[True, False, True], [False, False, False], [True, False, False]]
    assert t.provenance["combine"] == "mean" and t.provenance["plots_combined"] == 1
    assert t.plot_width_m == t.plot_length_m == 3.0  # the cells are the plots the field is flown on
    wide = import_table(write(tmp_path, text), xy=("x", "y"), cell=(4, 6), plot_length_m=4, classes=2, thresholds=[3])
    assert (wide.plot_length_m, wide.plot_width_m) == (4.0, 6.0)
    with pytest.raises(InputError, match=r"plot width .* 5 m but the samples are binned on 6 m"):
        import_table(write(tmp_path, text), xy=("x", "y"), cell=(4, 6), plot_width_m=5, classes=2, thresholds=[3])
    rect = import_table(write(tmp_path, text), xy=("x", "y"), plot_length_m=15, plot_width_m=1.8, classes=2,
                        thresholds=[3])
    assert rect.shape == (4, 1) and rect.plot_length_m == 15 and rect.plot_width_m == 1.8
    with pytest.raises(InputError, match="needs a cell size"):
        import_table(write(tmp_path, text), xy=("x", "y"))


@pytest.mark.parametrize(
    ("text", "kwargs", "needle"),
    [("row,col,count\n1,1,2\n", {"value": "cover"}, "no value column 'cover'"),
     ("row,col,count\n1,1,x\n", {}, "line 2: value column 'count' holds 'x'"),
     ("row,col,count\n1,1,2\n1,1,3\n", {}, r"\(row 1, col 1\) appears more than once \(lines 2, 3\)"),
     ("row,col,count\n", {}, "no data rows"),
     ("", {}, "empty"),
     ("row,col,count\n1,1,2\n1,2,3\n", {"classes": 2, "thresholds": [1, 2]}, "thresholds"),
     ("row,col,count\n1,1,2\n1,3000000000,3\n1,2,1\n", {}, "above the limit of 4,000,000 plots"),
     ("row,col,count\n1.5,1,2\n", {}, "row must be an integer"),
     ("row,col,count\nNA,1,2\n", {}, "line 2: no row"),
     ("row,col,count\n1,1,NA\n1,2,NA\n", {}, "no plot has a value"),
     ("row,col,count\n1,1,1e400\n", {}, "not finite"),
     ("row,col,count\n1,1,2\n1,2,3,4\n", {"delimiter": ","}, "line 3 has 4 entries"),
     ("a;b;c\n1;2\n", {}, "cannot tell the delimiter"),
     ('row,col,count\n1,1,"2\n1,2,3\n', {}, "quoted entry runs over"),
     ("row,col,count\n1,1,2\n", {"combine": "median"}, "unknown combine"),
     ("row,col,count\n1,1,2\n", {"plot_width_m": -1.0}, "plot width must be a positive"),
     ("row,col,count\n1,1,2\n", {"xy": ("x", "y"), "cell": 1}, "no x column 'x'")],
)
def test_bad_tables_name_the_fault(tmp_path, text, kwargs, needle):
    with pytest.raises(InputError, match=needle):
        import_table(write(tmp_path, text), **kwargs)


def test_binary_endless_and_oversized_tables_are_refused_quickly(tmp_path, monkeypatch):
    (tmp_path / "nul.csv").write_bytes(b"row,col,count\n\x00\x00")
    with pytest.raises(InputError, match="NUL bytes"):
        read_table(tmp_path / "nul.csv")
    with pytest.raises(InputError, match="NUL bytes"):
        read_table("/dev/zero")
    monkeypatch.setattr(fields.tables, "MAX_TABLE_BYTES", 1000)
    with pytest.raises(InputError, match="limit for tables"):
        read_table(write(tmp_path, "row,col,count\n" + "1,1,1\n" * 500))
    with pytest.raises(InputError, match="no such table"):
        read_table(tmp_path / "missing.csv")
    with pytest.raises(InputError, match="is a folder"):
        read_table(tmp_path)


def test_latin1_tables_are_read(tmp_path):
    (tmp_path / "l.csv").write_bytes("row;col;Unkr\xe4uter\n1;1;2\n1;2;0\n".encode("latin-1"))
    t = import_table(tmp_path / "l.csv", value="Unkräuter", classes=2, thresholds=[1])
    assert t.classes[0].tolist() == [[1, 0]]


# ----------------------------------------------------------------------------- truth files
def small_truth(**kw):
    values = np.array([[[0, 1, np.nan], [2, 5, 3]]])
    rule = ClassRule("thresholds", (1, 3), 3, lowest=0)
    classes = rule.apply(values)
    args = {"plot_width_m": 1.8, "plot_length_m": 15.0, "source": "test", "values": values,
            "provenance": {"x": 1}} | kw
    return TruthFields(classes, ~np.isnan(values), 3, rule, **args)


def test_save_and_load_round_trip(tmp_path):
    truth = small_truth()
    save_truth(truth, tmp_path / "t.npz")
    back = load_truth(tmp_path / "t.npz")
    assert back.n_classes == 3 and back.class_rule == truth.class_rule
    assert np.array_equal(back.classes, truth.classes) and np.array_equal(back.mask, truth.mask)
    assert np.array_equal(back.values, truth.values, equal_nan=True)
    assert (back.plot_width_m, back.plot_length_m, back.source, back.provenance) == (1.8, 15.0, "test", {"x": 1})
    assert back.classes.dtype == np.int8 and not back.classes.flags.writeable
    assert back.class_shares().tolist() == pytest.approx([0.2, 0.4, 0.4])
    assert load_truth(tmp_path / "t.npz", 3).n_classes == 3
    umask = os.umask(0o022)
    try:
        save_truth(truth, tmp_path / "shared.npz")
    finally:
        os.umask(umask)
    assert (tmp_path / "shared.npz").stat().st_mode & 0o777 == 0o644  # as any file the user writes, not 0600


def test_stored_k_is_refused_on_mismatch(tmp_path):
    save_truth(small_truth(), tmp_path / "t.npz")
    with pytest.raises(InputError, match=r"stored with K = 3 classes.*, not the 4 asked for: "
                                         r"pass --classes 3, or leave --classes out"):
        load_truth(tmp_path / "t.npz", 4)


def test_legacy_npy_still_reads(tmp_path, caplog):
    np.save(tmp_path / "old.npy", np.array([[[0, 1], [1, 0]]], dtype=np.int8))
    t = load_truth(tmp_path / "old.npy", 4)
    assert t.n_classes == 4 and t.class_rule.kind == "unstated" and t.mask.all()
    t = load_truth(tmp_path / "old.npy")
    assert t.n_classes == 2 and "stores no class count" in caplog.text
    np.save(tmp_path / "five.npy", np.full((2, 2), 5, dtype=np.int64))
    with pytest.raises(InputError, match=r"classes must lie in 0\.\.3, found 5\.\.5"):
        load_truth(tmp_path / "five.npy", 4)
    assert load_truth(tmp_path / "five.npy").n_classes == 6


def _npy_header(shape, dtype="|i1"):
    header = repr({"descr": dtype, "fortran_order": False, "shape": shape}).encode("latin1")
    header += b" " * (118 - len(header)) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def test_bad_truth_files_are_one_clear_error(tmp_path):
    (tmp_path / "zero.npy").write_bytes(b"")
    (tmp_path / "huge.npy").write_bytes(_npy_header((100000, 100000, 100000)))
    (tmp_path / "short.npy").write_bytes(_npy_header((1, 10, 10)) + b"\x00" * 10)
    np.save(tmp_path / "float.npy", np.zeros((1, 2, 2)))
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    np.save(tmp_path / "obj.npy", np.array([None, 1], dtype=object), allow_pickle=True)
    (tmp_path / "text.npy").write_text("not numpy")
    save_truth(small_truth(), tmp_path / "good.npz")
    with zipfile.ZipFile(tmp_path / "good.npz") as z:
        meta = json.loads(str(np.load(z.open("meta.npy"))))
    meta["version"] = 99
    np.savez(tmp_path / "future.npz", classes=np.zeros((1, 2, 2), np.int8), mask=np.ones((1, 2, 2), bool),
             meta=np.array(json.dumps(meta)))
    meta["version"], meta["n_classes"] = 1, 200
    np.savez(tmp_path / "k200.npz", classes=np.zeros((1, 2, 2), np.int8), mask=np.ones((1, 2, 2), bool),
             meta=np.array(json.dumps(meta)))
    meta["n_classes"] = 1 + len(meta["class_rule"]["cuts"])
    for name, key, value in (("rule.npz", "class_rule", "abc"), ("prov.npz", "provenance", [1, 2]),
                             ("wide.npz", "plot_width_m", 1e308)):
        np.savez(tmp_path / name, classes=np.zeros((1, 2, 2), np.int8), mask=np.ones((1, 2, 2), bool),
                 meta=np.array(json.dumps({**meta, key: value})))
    cases = {"zero.npy": "empty file", "huge.npy": "claims shape", "short.npy": "truncated",
             "float.npy": "integer classes", "other.npz": "not a fieldscout truth file: no 'classes'",
             "obj.npy": "Python objects", "text.npy": "neither a .npz", "missing.npz": "no such file",
             "future.npz": "version 99", "k200.npz": "from 2 to 32",
             "rule.npz": "class_rule must be a JSON object, got str", "prov.npz": "provenance must be a JSON object",
             "wide.npz": "plot_width_m must be a positive number of metres, at most 1000"}
    for name, needle in cases.items():
        with pytest.raises(InputError, match=needle):
            load_truth(tmp_path / name)
    with pytest.raises(InputError, match=r"saved as \.npz"):
        save_truth(small_truth(), tmp_path / "t.npy")


def test_truth_fields_check_their_arrays():
    with pytest.raises(InputError, match="must hold -1"):
        TruthFields(np.zeros((1, 2, 2), np.int8), np.array([[[True, False], [True, True]]]), 2,
                    ClassRule("thresholds", (1,), 2))
    with pytest.raises(InputError, match="no surveyed plot"):
        TruthFields(np.full((1, 2, 2), -1, np.int8), np.zeros((1, 2, 2), bool), 2, ClassRule("thresholds", (1,), 2))
    with pytest.raises(InputError, match=r"lie in 0\.\.1"):
        TruthFields(np.full((1, 2, 2), 3, np.int8), np.ones((1, 2, 2), bool), 2, ClassRule("thresholds", (1,), 2))
    with pytest.raises(InputError, match="positive number of metres"):
        small_truth(plot_width_m=0)


# ----------------------------------------------------------------------------- shipped data
def test_builtin_larvae_and_weeds():
    larvae = builtin("larvae")
    assert larvae.shape == (65, 20) and larvae.n_classes == 4 and larvae.n_unknown == 0
    assert larvae.class_rule.describe() == "thresholds: 0 | 1 | 2-3 | 4+"
    assert larvae.values.min() == 0 and larvae.values.max() == 9
    assert larvae.class_shares() == pytest.approx([0.547, 0.253, 0.167, 0.033], abs=6e-4)
    untreated = builtin("larvae-untreated")
    assert untreated.shape == (65, 5) and untreated.provenance["where"] == ["trt=T1"]
    assert np.array_equal(untreated.values[0], larvae.values[0][:, :5])
    weeds = builtin("weeds")
    assert weeds.shape == (67, 10) and weeds.n_unknown == 0
    assert weeds.class_rule.describe() == "thresholds: 0 | 1 | 2 | 3+"
    assert (weeds.plot_length_m, weeds.plot_width_m) == (15.0, 1.8)
    assert weeds.class_shares() == pytest.approx([0.681, 0.213, 0.082, 0.024], abs=6e-4)
    assert weeds.values.max() == 5 and "Cullis" in weeds.source and "CC BY-SA" in weeds.source
    assert builtin("weeds", classes=3).class_rule.kind == "zero-aware"
    with pytest.raises(InputError, match="unknown builtin field 'bugs'"):
        builtin("bugs")


def test_shipped_files_are_agridats_unmodified():
    larvae = fields.builtin_path("larvae").read_bytes()
    weeds = fields.builtin_path("weeds").read_bytes()
    assert len(larvae) == 23066 and larvae.count(b"\n") == 1301 and larvae.startswith(b"row\tcol\ty\tblock")
    assert len(weeds) == 14781 and weeds.count(b"\n") == 671 and weeds.startswith(b"gen row\tcol\tentry")
    assert b"\r" not in larvae + weeds


# ----------------------------------------------------------------------------- command line
def run_cli(*args, cwd, timeout=120):
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def test_import_table_cli_then_mission(tmp_path):
    rng = np.random.default_rng(0)
    lines = ["row,col,count"] + [f"{r},{c},{int(rng.poisson(3 + r))}" for r in range(1, 9) for c in range(1, 11)]
    write(tmp_path, "\n".join(lines), "larvae.csv")
    out = run_cli("import-table", "larvae.csv", "--out", "larvae.npz", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "K = 4, class rule quantiles" in out.stdout
    assert load_truth(tmp_path / "larvae.npz").shape == (8, 10)
    flown = run_cli("mission", "--truth", "larvae.npz", "--budget", "300", "--out", "m", cwd=tmp_path, timeout=300)
    assert flown.returncode == 0, flown.stderr


def test_import_table_cli_happy_paths(tmp_path):
    write(tmp_path, "row;col;count\n1;1;0\n1;2;0\n1;3;0\n2;1;0\n2;2;1\n2;3;4\n3;1;0\n3;2;2\n3;3;NA\n", "semi.csv")
    write(tmp_path, '"row" "col" "count" "field"\n"1" 1 1 0 "F1"\n"2" 1 2 3 "F1"\n"3" 1 1 9 "F2"\n'
                    '"4" 2 1 1 "F1"\n"5" 2 2 . "F1"\n', "r.txt")
    write(tmp_path, "row,col,seen\n1,1,Y\n1,2,N\n2,1,N\n2,2,Y\n", "cat.csv")
    write(tmp_path, "x,y,count\n0,0,1\n1,1,3\n5,5,4\n", "pts.csv")
    cases = [
        (("semi.csv", "--out", "a.npz"), ["zero-aware: 0 |", "1 NA values", "delimiter ';'"]),
        (("semi.csv", "--delimiter", "semicolon", "--rule", "quantiles", "--classes", "2", "--out", "a2.npz"),
         ["quantiles: 0 | 1+", "K = 2"]),
        (("r.txt", "--where", "field=F1", "--classes", "2", "--thresholds", "1", "--out", "b.npz"),
         ["R row names dropped", "field=F1", "(1 unknown)"]),
        (("cat.csv", "--value", "seen", "--map", "Y=1,N=0", "--classes", "2", "--thresholds", "1", "--out", "c.npz"),
         ["class shares [0.5, 0.5]"]),
        (("pts.csv", "--xy", "x,y", "--cell", "3", "--classes", "2", "--thresholds", "3", "--plot-length", "3",
          "--plot-width", "3", "--out", "d.npz"), ["binned on 3 x 3 m cells", "1 plots combine several records by mean",
                                                    "(2 unknown)"]),
        (("--builtin", "weeds", "--out", "w.npz"), ["67 x 10 plots", "0 | 1 | 2 | 3+", "15 m along the rows"]),
        (("--builtin", "larvae", "--out", "l.npz"), ["65 x 20 plots", "0 | 1 | 2-3 | 4+", "[0.547, 0.253"]),
    ]
    for args, needles in cases:
        out = run_cli("import-table", *args, cwd=tmp_path)
        assert out.returncode == 0, (args, out.stderr)
        for needle in needles:
            assert needle in out.stdout, (args, needle, out.stdout)
    assert load_truth(tmp_path / "b.npz").classes[0].tolist() == [[0, 1], [1, -1]]
    assert load_truth(tmp_path / "c.npz").classes[0].tolist() == [[1, 0], [0, 1]]
    d = load_truth(tmp_path / "d.npz")
    assert d.values[0][0, 0] == 2.0 and d.mask[0].tolist() == [[True, False], [False, True]]
    # the stored K is used or refused: 2 classes flown with the default 4 would score wrongly
    write(tmp_path, grid_table([[0, 1, 2], [3, 0, 1]]), "k2.csv")
    assert run_cli("import-table", "k2.csv", "--classes", "2", "--out", "k2.npz", cwd=tmp_path).returncode == 0
    refused = run_cli("show", "k2.npz", "--classes", "4", "--out", "k2.png", cwd=tmp_path)
    assert refused.returncode == 2 and "stored with K = 2 classes" in refused.stderr
    assert "pass --classes 2" in refused.stderr and len(refused.stderr.strip().splitlines()) == 1
    for given in ([], ["--classes", "2"]):  # show takes the stored K
        shown = run_cli("show", "k2.npz", *given, "--out", "k2.png", cwd=tmp_path)
        assert shown.returncode == 0, shown.stderr


def test_show_draws_a_field_on_its_stored_plots(tmp_path):
    import matplotlib.image

    assert run_cli("import-table", "--builtin", "weeds", "--out", "w.npz", cwd=tmp_path).returncode == 0
    shown = run_cli("show", "w.npz", "--out", "w.png", cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    height, width = matplotlib.image.imread(tmp_path / "w.png").shape[:2]
    assert width > height  # 10 plots of 15 m by 67 of 1.8 m: 150 m x 121 m, wider than tall
    refused = run_cli("show", "w.npz", "--plot-length", "3", "--out", "x.png", cwd=tmp_path)
    assert refused.returncode == 2 and "stored" in refused.stderr and not (tmp_path / "x.png").exists()


def test_import_table_cli_bad_input_is_one_line_and_status_2(tmp_path):
    write(tmp_path, "row,col,count\n1,1,2\n1,3000000000,3\n1,2,1\n", "far.csv")
    write(tmp_path, grid_table([[0, 1], [2, 3]]), "ok.csv")
    write(tmp_path, "row,col,count\n1,1,2\n1,1,3\n", "dup.csv")
    write(tmp_path, "row,col,count\n1,1,2\n1,2,3\n2,1,0\n2,2,1\n100000,2,4\n", "typo.csv")  # 10 typed 100000
    write(tmp_path, "row,col,count\n1,1,Y\n", "cat.csv")
    (tmp_path / "zero.npy").write_bytes(b"")
    (tmp_path / "huge.npy").write_bytes(_npy_header((100000, 100000, 100000)))
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    (tmp_path / "keep.npz").write_bytes(b"precious")
    cases = [
        ("import-table", "missing.csv"),
        ("import-table", "ok.csv", "--cell", "2"),  # bins of point samples, without --xy
        ("import-table", "/dev/zero"),
        ("import-table", "far.csv"),
        ("import-table", "ok.csv", "--classes", "200"),
        ("import-table", "ok.csv", "--classes", "1"),
        ("import-table", "ok.csv", "--out", "x.npy"),
        ("import-table", "ok.csv", "--where", "field"),
        ("import-table", "ok.csv", "--where", "count=77"),
        ("import-table", "ok.csv", "--map", "Y"),
        ("import-table", "ok.csv", "--delimiter", "ab"),
        ("import-table", "ok.csv", "--thresholds", "1,x"),
        ("import-table", "ok.csv", "--xy", "x"),
        ("import-table", "ok.csv", "--xy", "row,col"),
        ("import-table", "ok.csv", "--plot-width", "-2"),
        ("import-table", "ok.csv", "--xy", "row,col", "--cell", "0"),
        ("import-table", "ok.csv", "--delimiter", ";"),
        ("import-table", "dup.csv"),
        ("import-table", "typo.csv"),
        ("import-table", "cat.csv"),
        ("import-table", "ok.csv", "--builtin", "weeds"),
        ("import-table",),
        ("import-table", "--builtin", "bugs"),
        ("import-table", "dup.csv", "--out", "keep.npz"),
        ("show", "zero.npy"),
        ("show", "huge.npy"),
        ("show", "other.npz"),
        ("mission", "--truth", "other.npz"),
    ]
    for args in cases:
        out = run_cli(*args, cwd=tmp_path)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 2, (args, out.stderr)
        assert len(lines) == 1 and "error" in lines[0], (args, out.stderr)
        assert "Traceback" not in out.stderr, args
    assert (tmp_path / "keep.npz").read_bytes() == b"precious"  # nothing already written is lost
    assert not (tmp_path / "field.npz").exists()


def test_import_table_names_a_bad_line_rather_than_the_delimiter(tmp_path):
    good = grid_table(np.arange(20).reshape(4, 5) % 4)
    write(tmp_path, good + "1,2\n", "short.csv")
    write(tmp_path, good + "1,2,3,4\n", "long.csv")
    write(tmp_path, "# my survey\n" + good, "comment.csv")
    write(tmp_path, "row,col,count\n" + "9" * 100_000 + ",1,2\n1,2,3\n", "wide.csv")
    write(tmp_path, good, "ok.csv")
    for name, says in (("short.csv", "has 2 entries, the header 3"), ("long.csv", "has 4 entries, the header 3"),
                       ("comment.csv", "starts with '#'")):
        out = run_cli("import-table", name, cwd=tmp_path)
        assert out.returncode == 2 and says in out.stderr, (name, out.stderr)
    wide = run_cli("import-table", "wide.csv", cwd=tmp_path)
    assert wide.returncode == 2 and len(wide.stderr) < 1000 and "characters ..." in wide.stderr, wide.stderr[:500]
    for args, says in ((("--map", "Y=1,N=0,Y=2"), "mapped twice"), (("--source", ""), "empty")):
        out = run_cli("import-table", "ok.csv", *args, cwd=tmp_path)
        assert out.returncode == 2 and says in out.stderr, (args, out.stderr)
    write(tmp_path, "row,col,count\n0,0,0\n0,1,1\n0,2,2\n1,0,3\n1,1,4\n1,2,5\n", "from0.csv")
    zeros = run_cli("import-table", "from0.csv", "--na", "0", "--out", "z.npz", cwd=tmp_path)  # row 0, col 0 stay
    assert zeros.returncode == 0 and "a field of 2 x 3 plots (1 unknown)" in zeros.stdout, zeros.stderr
    flat = run_cli("import-table", "ok.csv", "--thresholds", "100,200,300", cwd=tmp_path)
    assert flat.returncode == 0 and "warning: every surveyed plot is class 0" in flat.stderr, flat.stderr
