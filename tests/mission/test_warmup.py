"""compile_kernels compiles every numeric kernel a mission uses, so no decision pays for a compile.

Checked exactly, not by timing: in a fresh interpreter, the numba signatures that exist after
``compile_kernels()`` are all there are once missions of every strategy, both cost models, a
learned prior, a noisy camera and K = 3 have flown.
"""

from __future__ import annotations

from ..conftest import compiled_after_warm_up

FLIGHTS = """
for k in (4, 3):
    model = fs.mrf.m1(fs.FieldGrid(7, 9), n_classes=k)
    truth = model.sample(1, seed=1)[0]
    for strategy in STRATEGIES:
        for cost_model, budget in (("paper", 150.0), ("energy", 6000.0)):
            for learn in (False, True):
                Mission(strategy, {}, cost_model, budget, seed=2, learn=learn).fly(model, truth)
    noisy = NoisySensor.symmetric(truth, k, 0.1, seed=3)
    Mission("survey", {}, "energy", 6000.0, seed=2, learn=True).fly(model, truth, sensor=noisy)
"""


def test_no_kernel_is_compiled_after_the_warm_up():
    new = compiled_after_warm_up(FLIGHTS)
    assert new == {}, f"compiled during missions, not by compile_kernels: {new}"
