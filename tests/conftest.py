import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import fieldscout as fs


@pytest.fixture(scope="session")
def paper_grid() -> fs.FieldGrid:
    """The paper's 17 x 25 field of 3 m plots (425 plots)."""
    return fs.FieldGrid(17, 25, 3.0)


@pytest.fixture(scope="session")
def m1_fields(paper_grid):
    return fs.mrf.m1(paper_grid).sample(40, seed=11)


@pytest.fixture(scope="session")
def m2_fields(paper_grid):
    return fs.mrf.m2(paper_grid).sample(40, seed=12)


def random_observations(grid, truth, count, seed):
    rng = np.random.default_rng(seed)
    plots = rng.choice(grid.n_plots, size=count, replace=False)
    return dict(zip(plots.tolist(), np.asarray(truth).ravel()[plots].tolist(), strict=True))


_COMPILE_PRELUDE = """
import json
import fieldscout as fs
from fieldscout.mission import Mission, NoisySensor
from fieldscout.mission.warmup import compile_kernels, compiled_signatures
from fieldscout.strategies import STRATEGIES

compile_kernels()
before = compiled_signatures()
"""

_COMPILE_REPORT = """
after = compiled_signatures()
new = {f: sorted(set(s) - set(before.get(f, []))) for f, s in after.items()}
print(json.dumps({f: s for f, s in new.items() if s}))
"""


def compiled_after_warm_up(flights: str) -> dict[str, list[str]]:
    """The numba signatures that ``flights`` (Python code flying missions) compiled in a fresh
    interpreter after :func:`~fieldscout.mission.warmup.compile_kernels` had run (``fs``,
    ``Mission``, ``NoisySensor`` and ``STRATEGIES`` are in scope)."""
    script = _COMPILE_PRELUDE + textwrap.dedent(flights) + _COMPILE_REPORT
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])
