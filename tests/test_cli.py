import subprocess
import sys

import numpy as np


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def test_generate_then_show(tmp_path):
    out = run_cli("generate", "--model", "m2", "--count", "3", "--seed", "4", "--out", "f.npy",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    fields = np.load(tmp_path / "f.npy")
    assert fields.shape == (3, 17, 25) and fields.dtype == np.int8
    again = run_cli("generate", "--model", "m2", "--count", "3", "--seed", "4", "--out", "g.npy",
                    cwd=tmp_path)
    assert again.returncode == 0 and np.array_equal(np.load(tmp_path / "g.npy"), fields)
    shown = run_cli("show", "f.npy", "--index", "2", "--out", "pic.png", cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    assert (tmp_path / "pic.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_generated_fields_keep_their_class_count_and_plot_size(tmp_path):
    """A sample need not show its top class: the default .npz stores K, so a mission over it
    neither guesses K nor warns (a .npy of 5-class fields whose top class is rare came back K = 4)."""
    out = run_cli("generate", "--classes", "5", "--count", "2", "--plot-size", "2", "--seed", "1", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    from fieldscout.fields import load_truth

    truth = load_truth(tmp_path / "fields.npz")
    assert truth.n_classes == 5 and truth.classes.shape == (2, 17, 25) and truth.mask.all()
    assert truth.plot_width_m == truth.plot_length_m == 2.0 and "generate --model m1 --seed 1" in truth.source
    flown = run_cli("mission", "--truth", "fields.npz", "--index", "1", "--budget", "60", "--no-learn", "--out", "run",
                    cwd=tmp_path)
    assert flown.returncode == 0, flown.stderr
    assert "class count" not in flown.stderr
    import json

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["n_classes"] == 5 and summary["plot_width_m"] == 2.0


def test_a_bare_npy_of_other_than_four_classes_says_what_to_give(tmp_path):
    out = run_cli("generate", "--classes", "3", "--count", "1", "--rows", "4", "--cols", "5", "--out", "f.npy",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "does not store K = 3; give --classes 3" in out.stderr
    four = run_cli("generate", "--count", "1", "--rows", "4", "--cols", "5", "--seed", "1", "--plot-size", "3",
                   "--out", "g.npy", cwd=tmp_path)  # the default plot size: nothing lost
    assert four.returncode == 0, four.stderr
    assert ("note:" in four.stderr) == (np.load(tmp_path / "g.npy").max() < 3)  # a sample without class 3


def test_bad_input_is_one_line_and_status_2(tmp_path):
    np.save(tmp_path / "bad.npy", np.full((1, 3, 3), 9, dtype=np.int8))
    np.save(tmp_path / "ok.npy", np.zeros((2, 3, 3), dtype=np.int8))
    cases = [
        ("show", "missing.npy"),
        ("show", "bad.npy", "--classes", "4"),
        ("show", "ok.npy", "--index", "5"),
        ("generate", "--count", "0"),
        ("generate", "--model", "m9"),
        ("generate", "--out", "fields.csv"),
        ("generate", "--classes", "33"),  # more than a truth file stores: refused before sampling
        ("generate", "--sweeps", "0"),  # a uniform random field, not a Gibbs sample
        ("generate", "--out", "ok.npy"),  # exists: maybe the only copy of a survey; --force replaces it
        ("generate", "--out", "new.npy", "--plot-width", "1.8"),  # a .npy would drop the plot size
        ("show", "ok.npy", "--out", "notes.txt"),  # the picture is a PNG
        ("generate", "--count", "x"),  # argparse's own errors read as the commands' do
        ("generate", "--sweeps", "99999999999"),  # would run for days without a word
        ("show", "ok.npy", "--out", "mine.png"),  # a file of the user's that is no picture
        ("show", ""),
        ("mission", "--rows", "4", "--cols", "5", "--index", "3"),  # --index without --truth
        ("mission", "--rows", "4", "--cols", "5", "--strategy", "replanning(n_goals=3)", "--n-goals", "4"),
        ("mission", "--rows", "4", "--cols", "5", "--beta", "1e23"),
        ("mission", "--rows", "4", "--cols", "5", "--plot-size", "1e308"),
        ("mission", "--truth", ""),
        ("campaign", "--rows", "4", "--cols", "5", "--count", "1", "--scheduler", ""),
        ("import-table", "pts.csv", "--xy", "x,y", "--cell", "3", "--row", "r", "--out", "p.npz"),
    ]
    (tmp_path / "mine.png").write_text("my notes")
    (tmp_path / "junk.npy").write_text("not numpy")
    cases.append(("show", "junk.npy"))
    for args in cases:
        out = run_cli(*args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fieldscout: error: "), (args, out.stderr)
        assert "Traceback" not in out.stderr
    assert np.load(tmp_path / "ok.npy").shape == (2, 3, 3) and not (tmp_path / "notes.txt").exists()
    assert (tmp_path / "mine.png").read_text() == "my notes" and not (tmp_path / "fieldscout-out").exists()
    assert not (tmp_path / "new.npy").exists()
    assert run_cli("generate", "--count", "1", "--rows", "3", "--cols", "3", "--out", "ok.npy", "--force",
                   cwd=tmp_path).returncode == 0


def test_help_version_and_python_m(tmp_path):
    from fieldscout import __version__
    from fieldscout.cli import DESCRIPTION

    helped = run_cli("--help", cwd=tmp_path)
    assert helped.returncode == 0
    flat = " ".join(helped.stdout.split())
    assert " ".join(DESCRIPTION.split()) in flat  # the whole description, not a cut sentence
    for command in ("mission", "campaign", "generate", "import-table"):
        assert command in helped.stdout
    version = run_cli("--version", cwd=tmp_path)
    assert version.returncode == 0 and version.stdout.strip() == f"fieldscout {__version__}"
    as_module = subprocess.run([sys.executable, "-m", "fieldscout", "--version"], cwd=tmp_path,
                               capture_output=True, text=True, timeout=120)
    assert as_module.returncode == 0 and as_module.stdout.strip() == f"fieldscout {__version__}"


def test_flag_errors_name_the_flag(tmp_path):
    for args, flag in ((("mission", "--plot-size", "0"), "--plot-size"), (("mission", "--noise", "1.5"), "--noise"),
                       (("mission", "--bearing", "nan"), "--bearing"), (("mission", "--classes", "200"), "--classes"),
                       (("mission", "--sampling-limit", "0"), "--sampling-limit")):
        out = run_cli(*args, cwd=tmp_path)
        assert out.returncode == 2 and flag in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_importing_fieldscout_leaves_the_matplotlib_backend_alone():
    code = ("import matplotlib; matplotlib.use('pdf'); import fieldscout, fieldscout.plotting, "
            "fieldscout.experiments.report; print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "pdf"


def test_a_read_only_install_gets_a_private_numba_cache(tmp_path):
    """When neither the package folder nor the home folder can be written, numba's cache goes to a
    private temporary folder instead of failing at import (issue 12: even --help failed)."""
    code = f"""
import os, tempfile
tempfile.tempdir = {str(tmp_path)!r}
real = os.access
os.access = lambda p, mode, **kw: False if mode & os.W_OK else real(p, mode, **kw)
os.environ.pop("NUMBA_CACHE_DIR", None)
import fieldscout
print(os.environ["NUMBA_CACHE_DIR"])
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env={k: v for k, v in __import__("os").environ.items() if k != "NUMBA_CACHE_DIR"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().startswith(str(tmp_path / "fieldscout-numba-"))


def test_cache_dir_choice():
    from pathlib import Path

    from fieldscout._numba_cache import choose_cache_dir

    pkg = Path("/pkg")
    assert choose_cache_dir(pkg, {"NUMBA_CACHE_DIR": "/mine"}, lambda p: False) is None
    assert choose_cache_dir(pkg, {"HOME": "/h"}, lambda p: p == pkg) is None
    assert choose_cache_dir(pkg, {"HOME": "/h"}, lambda p: str(p).startswith("/h")) is None
    assert "fieldscout-numba-" in choose_cache_dir(pkg, {"HOME": "/h"}, lambda p: False)


def test_comma_lists_refuse_empty_and_repeated_entries_and_out_must_be_a_folder(tmp_path):
    (tmp_path / "a.npz").write_bytes(b"mine")
    for args, says in ((("--model", "m1,m1"), "m1 given twice"), (("--model", "m1,"), "empty entry"),
                       (("--budgets", "10,,20"), "empty entry"), (("--out", "a.npz"), "a.npz is a file, not a folder")):
        out = run_cli("campaign", "--rows", "6", "--cols", "6", "--count", "2", *args, cwd=tmp_path)
        assert out.returncode == 2 and says in out.stderr and "Traceback" not in out.stderr, (args, out.stderr)
    out = run_cli("campaign", "--truth", ",builtin:weeds", cwd=tmp_path)
    assert out.returncode == 2 and "empty entry" in out.stderr, out.stderr
    out = run_cli("mission", "--rows", "6", "--cols", "6", "--budget", "20", "--out", "a.npz", cwd=tmp_path)
    assert out.returncode == 2 and "is a file, not a folder" in out.stderr, out.stderr
    assert (tmp_path / "a.npz").read_bytes() == b"mine"


def test_resume_and_force_together_are_refused(tmp_path):
    done = run_cli("mission", "--rows", "6", "--cols", "6", "--budget", "20", "--no-learn", "--out", "m", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    before = {p.name: p.read_bytes() for p in (tmp_path / "m").iterdir() if p.is_file()}
    out = run_cli("mission", "--resume", "m", "--force", cwd=tmp_path)
    assert out.returncode == 2 and "give one of them" in out.stderr, out.stderr
    assert {p.name: p.read_bytes() for p in (tmp_path / "m").iterdir() if p.is_file()} == before


def test_a_huge_budget_reads_short_in_the_progress_lines(tmp_path):
    out = run_cli("mission", "--rows", "6", "--cols", "6", "--budget", "1e308", "--no-learn", "--out", "m",
                  cwd=tmp_path)
    assert out.returncode == 0 and "1e+308 m left" in out.stderr and max(map(len, out.stderr.splitlines())) < 200
