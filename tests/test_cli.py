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


def test_bad_input_is_one_line_and_status_2(tmp_path):
    np.save(tmp_path / "bad.npy", np.full((1, 3, 3), 9, dtype=np.int8))
    np.save(tmp_path / "ok.npy", np.zeros((2, 3, 3), dtype=np.int8))
    cases = [
        ("show", "missing.npy"),
        ("show", "bad.npy", "--classes", "4"),
        ("show", "ok.npy", "--index", "5"),
        ("generate", "--count", "0"),
        ("generate", "--model", "m9"),
    ]
    (tmp_path / "junk.npy").write_text("not numpy")
    cases.append(("show", "junk.npy"))
    for args in cases:
        out = run_cli(*args, cwd=tmp_path)
        assert out.returncode == 2, (args, out.stderr)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and "error" in lines[0], (args, out.stderr)
        assert "Traceback" not in out.stderr
