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
