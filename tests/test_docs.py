"""The Python examples of the README and of docs/learning.md run as written (a copied example
that fails is the first thing a new user meets)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = str(ROOT / "src")


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(encoding="utf-8"), flags=re.S)


@pytest.mark.parametrize("doc", ["README.md", "docs/learning.md"])
def test_the_python_examples_run(doc, tmp_path):
    blocks = _python_blocks(ROOT / doc)
    assert blocks, f"{doc} has no python block"
    for block in blocks:
        out = subprocess.run([sys.executable, "-c", block], cwd=tmp_path, capture_output=True, text=True,
                             timeout=300, env={**os.environ, "PYTHONPATH": SRC})
        assert out.returncode == 0, f"{doc}:\n{block}\n{out.stderr[-2000:]}"
