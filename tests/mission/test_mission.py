import numpy as np
import pytest

import fieldscout as fs
from fieldscout.errors import InputError
from fieldscout.mission import (
    NoisySensor,
    SimulatedUAV,
    TruthSensor,
    check_vehicle,
    energy_cost_model,
    get_cost_model,
    paper_cost_model,
    run_mission,
)
from fieldscout.strategies import STRATEGIES


@pytest.fixture(scope="module")
def small():
    grid = fs.FieldGrid(8, 10)
    model = fs.mrf.m1(grid)
    return model, model.sample(1, seed=5)[0]


def _strip(trace):
    return [{k: v for k, v in row.items() if k != "compute_s"} for row in trace]


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_every_strategy_flies_end_to_end_within_budget(small, name):
    model, truth = small
    res = run_mission(truth, model, name, "paper", budget=300.0, seed=2)
    s = res.summary
    assert s["strategy"] == name and 0 < s["observations"] <= 40
    assert s["distance_m"] <= 300.0 + 1e-9
    assert len(res.trace) == s["observations"] == len(set(res.path))
    dist = [r["distance_m"] for r in res.trace]
    assert dist == sorted(dist) and all(r["budget_left"] >= -1e-9 for r in res.trace)
    # the trace's metrics are those of the final map
    assert res.trace[-1]["ces"] == pytest.approx(s["ces"])
    assert s["ces"] == pytest.approx(fs.ces(res.estimate, truth))
    for row in res.trace:
        assert row["observed"] == truth.ravel()[row["plot"]] == row["truth"]
    again = run_mission(truth, model, name, "paper", budget=300.0, seed=2)
    assert _strip(again.trace) == _strip(res.trace)


def test_sampling_limit_stops_the_mission(small):
    model, truth = small
    res = run_mission(truth, model, "lattice", "paper", budget=1e9, sampling_limit=0.25)
    assert res.summary["observations"] == 20 and res.summary["stop_reason"] == "sampling limit reached"


def test_replanning_counts_replans_and_observes_more_than_one_plan(small):
    model, truth = small
    res = run_mission(truth, model, "replanning", "paper", budget=1e9, strategy_options={"n_goals": 4})
    assert res.summary["replans"] >= 2
    assert res.trace[-1]["replans"] == res.summary["replans"]


def test_energy_model_never_spends_the_return_reserve(small):
    model, truth = small
    cm = energy_cost_model()
    budget = 25_000.0
    res = run_mission(truth, model, "replanning", cm, budget=budget)
    g = model.grid
    launch = res.launch
    for row in res.trace:
        back = cm.energy_per_m_j * g.distance_m(row["plot"], launch, "euclidean")
        assert row["budget_left"] >= back - 1e-6
    assert res.summary["energy_j"] <= budget
    assert res.summary["stop_reason"] == "the budget allows no further observation"


def test_noisy_sensor_updates_with_the_confusion_likelihood(small):
    model, truth = small
    sensor = NoisySensor.symmetric(truth, 4, 0.3, seed=1)
    res = run_mission(truth, model, "greedy-constrained", "paper", budget=200.0, sensor=sensor)
    post = res.posterior
    assert not post.observed and len(post.likelihoods) == res.summary["observations"]
    first = res.path[0]
    assert post.marginals[first].max() < 1.0  # soft evidence, not clamped
    wrong = sum(r["observed"] != r["truth"] for r in res.trace)
    assert 0 < wrong < len(res.trace)
    # draws depend on (seed, plot, visit), not on the order of the flight
    a = NoisySensor.symmetric(truth, 4, 0.3, seed=1)
    b = NoisySensor.symmetric(truth, 4, 0.3, seed=1)
    assert [a.observe(p) for p in (3, 7, 9)] == [b.observe(p) for p in (9, 7, 3)][::-1]


def test_simulator_passes_the_vehicle_conformance_check(small):
    model, _ = small
    uav = SimulatedUAV(model.grid, paper_cost_model(), 100.0, launch=0)
    check_vehicle(uav, model.grid)
    assert uav.distance_m == 6.0 and uav.position == 0


def test_replay_of_a_foreign_journal_is_refused(small):
    model, truth = small
    res = run_mission(truth, model, "replanning", "paper", budget=300.0)
    fake = [{"type": "observation", "step": 0, "plot": (res.path[0] + 1) % 80, "observed": 0}]
    with pytest.raises(InputError, match="not the journal of this mission"):
        run_mission(truth, model, "replanning", "paper", budget=300.0, replay=fake)


@pytest.mark.parametrize(
    ("kwargs", "needle"),
    [({"strategy": "zigzag"}, "unknown strategy"), ({"budget": -1.0}, "budget"),
     ({"cost_model": "fuel"}, "unknown cost model"), ({"sampling_limit": 0.0}, "sampling_limit")],
)
def test_bad_mission_arguments(small, kwargs, needle):
    model, truth = small
    with pytest.raises(ValueError, match=needle):
        run_mission(truth, model, **{"strategy": "greedy", **kwargs})


def test_bad_truth(small):
    model, truth = small
    with pytest.raises(ValueError, match="shape"):
        run_mission(truth[:, :5], model)
    with pytest.raises(ValueError, match="classes"):
        run_mission(truth + 4, model)


def test_cost_models():
    assert get_cost_model("paper").metric == "manhattan"
    e = get_cost_model("energy")
    assert e.return_to_launch and e.budget_unit == "J" and e.energy(10.0, 1) == 290.0 + 700.0


def test_mission_on_a_masked_field_never_targets_outside():
    grid = fs.FieldGrid(8, 10)
    rr, cc = np.indices(grid.shape)
    mask = ((rr - 3.5) ** 2 / 16 + (cc - 4.5) ** 2 / 25 <= 1.0).ravel()  # an elliptic field
    model = fs.mrf.m1(grid, mask=mask)
    truth = model.sample(1, seed=3)[0]
    for name in STRATEGIES:
        res = run_mission(truth, model, name, "paper", budget=400.0)
        assert all(mask[p] for p in res.path), name
        assert res.summary["observations"] <= int(0.5 * mask.sum())
        assert res.summary["ces"] == pytest.approx(fs.ces(res.estimate, truth, mask))


def test_replanning_uses_its_budget_after_the_neighbour_rule_runs_dry():
    """On the paper's field the coverage rule leaves no goal at ~35 %; with budget left the
    strategy goes on over plots next to observed ones, up to the sampling limit."""
    grid = fs.FieldGrid(17, 25)
    model = fs.mrf.m1(grid)
    truth = model.sample(1, seed=100)[0]
    relaxed = run_mission(truth, model, "replanning", "paper", 4500.0)
    strict = run_mission(truth, model, "replanning", "paper", 4500.0,
                         strategy_options={"relax_when_exhausted": False})
    assert strict.summary["observations"] < 0.4 * 425 < relaxed.summary["observations"]
    assert relaxed.summary["stop_reason"] == "sampling limit reached"
    assert len(set(relaxed.path)) == len(relaxed.path)


def _lattice_on_a_small_field():
    model = fs.mrf.m1(fs.FieldGrid(4, 5))
    return model, model.sample(1, seed=1)[0], fs.Mission("lattice", budget=60)


def test_a_bad_header_or_sensor_is_refused_before_the_journal_is_touched(tmp_path):
    model, truth, mission = _lattice_on_a_small_field()
    journal = tmp_path / "keep.jsonl"
    mission.fly(model, truth, journal=journal)
    kept = journal.read_bytes()
    for header, says in (({"note": np.float32(1)}, "plain JSON data"), ({"truth": "x"}, "'truth'"),
                         ({"version": 99}, "'version'"), ({"mission": {}}, "journal's own")):
        with pytest.raises(fs.InputError, match=says):
            mission.fly(model, truth, journal=journal, header=header, overwrite_journal=True)
        assert journal.read_bytes() == kept
    for sensor, says in ((TruthSensor(np.zeros((3, 3), int)), "9 plots, the field 20"), (object(), "no observe"),
                         (NoisySensor.symmetric(truth, 5, 0.1), "sees 5 classes, the model has 4")):
        with pytest.raises(fs.InputError, match=says):
            mission.fly(model, truth, sensor=sensor)


def test_a_journal_already_there_is_not_replaced_unless_asked(tmp_path):
    model, truth, mission = _lattice_on_a_small_field()
    journal = tmp_path / "j.jsonl"
    first = mission.fly(model, truth, journal=journal)
    kept = journal.read_bytes()
    with pytest.raises(fs.InputError, match=r"j.jsonl exists already .*resume it.*overwrite_journal=True"):
        mission.fly(model, truth, journal=journal)
    with pytest.raises(fs.InputError, match="exists already"):
        fs.run_mission(truth, model, "random", "paper", 60.0, journal=journal)
    assert journal.read_bytes() == kept
    other = tmp_path / "notes.txt"
    other.write_text("a user's notes\n")
    with pytest.raises(fs.InputError, match=r"notes\.txt exists already"):
        mission.fly(model, truth, journal=other)
    assert other.read_text() == "a user's notes\n"
    again = mission.fly(model, truth, journal=journal, overwrite_journal=True)
    assert again.path == first.path and journal.read_bytes() == kept  # same mission, same bits
    (tmp_path / "empty.jsonl").touch()  # an empty file holds nothing to lose
    assert mission.fly(model, truth, journal=tmp_path / "empty.jsonl").path == first.path


def test_a_truth_marked_minus_one_outside_the_field_flies(tmp_path):
    """The campaign's field files mark plots outside the field -1: run_mission takes them as they are."""
    inside = np.ones((4, 5), bool)
    inside[0, :2] = False
    model = fs.mrf.m1(fs.FieldGrid(4, 5), mask=inside)
    truth = model.sample(1, seed=0)[0].astype(int)
    zeros = run_mission(np.where(inside, truth, 0), model, "lattice", "paper", 60)
    marked = run_mission(np.where(inside, truth, -1), model, "lattice", "paper", 60)
    assert marked.path == zeros.path and marked.summary["ces"] == zeros.summary["ces"]
    truth[1, 1] = 7
    with pytest.raises(InputError, match=r"inside the field must lie in 0\.\.3, found 0\.\.7"):
        run_mission(truth, model, "lattice", "paper", 60)
