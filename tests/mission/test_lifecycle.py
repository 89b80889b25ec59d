"""The mission layer's contracts: strategies with a lifecycle, one budget rule, observers, replay."""

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.costs import affordable, energy_cost_model, paper_cost_model
from fieldscout.errors import BudgetExceededError, FieldscoutError, JournalMismatchError
from fieldscout.mission import (
    Mission,
    Replay,
    SimulatedUAV,
    check_sensor,
    check_strategy,
    read_journal,
    run_mission,
)
from fieldscout.mission.vehicle import TruthSensor
from fieldscout.strategies import STRATEGIES, make_strategy


@pytest.fixture(scope="module")
def small():
    model = fs.mrf.m1(fs.FieldGrid(8, 10))
    return model, model.sample(1, seed=5)[0]


@pytest.mark.parametrize("name", list(STRATEGIES))
def test_one_strategy_object_flies_two_identical_missions(small, name):
    """Issue 12: a reused Lattice() made 0 observations, a reused Replanning() 36 with 23 replans."""
    model, truth = small
    strategy = make_strategy(name)
    first = run_mission(truth, model, strategy, "paper", 300.0, seed=2)
    second = run_mission(truth, model, strategy, "paper", 300.0, seed=2)
    fresh = run_mission(truth, model, name, "paper", 300.0, seed=2)
    assert first.path == second.path == fresh.path and len(first.path) > 0
    assert first.summary["replans"] == second.summary["replans"] == fresh.summary["replans"]
    check_strategy(strategy)


def test_numpy_scalars_are_numbers(small):
    model, truth = small
    res = run_mission(truth, model, "lattice", "paper", np.float32(200.0), np.int64(1),
                      sampling_limit=np.float64(0.3))
    assert res.summary["budget"] == 200.0 and res.summary["seed"] == 1


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"budget": float("nan")}, "budget"), ({"budget": True}, "budget"), ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"), ({"sampling_limit": 1.5}, "sampling_limit"), ({"launch": -3}, "launch"),
    ({"strategy": "replanning", "strategy_options": {"n_goals": 0}}, "n_goals"),
    ({"strategy": "replanning", "strategy_options": {"colour": "red"}}, "colour"),
])
def test_bad_settings_are_one_clear_error(kwargs, needle):
    with pytest.raises(fs.InputError, match=needle):
        Mission(**kwargs)


def test_mission_config_round_trips_through_json(small):
    import json

    m = Mission("replanning", {"n_goals": 7}, energy_cost_model(), 30_000, seed=4, sampling_limit=0.4)
    again = Mission.from_config(json.loads(json.dumps(m.to_config())))
    assert again == m
    model, truth = small
    assert again.fly(model, truth).path == m.fly(model, truth).path


def test_the_budget_rule_is_one_function():
    """The view, the simulator and the planner's task agree on what fits, return included."""
    grid = fs.FieldGrid(5, 5)
    cm = energy_cost_model()
    launch = 0
    uav = SimulatedUAV(grid, cm, 2_000.0, launch)
    mask = affordable(cm, grid, uav.position, np.arange(25), launch, uav.remaining_budget)
    for plot in range(25):
        probe = SimulatedUAV(grid, cm, 2_000.0, launch)
        if mask[plot]:
            probe.fly_to(plot)
            probe.hover_for_observation()
            back = cm.budget_per_m * grid.distance_m(plot, launch, cm.metric)
            assert probe.remaining_budget >= back - 1e-9
        else:
            with pytest.raises(BudgetExceededError):
                probe.fly_to(plot)
                probe.hover_for_observation()


def test_the_simulator_keeps_the_return_reserve_when_flying():
    grid = fs.FieldGrid(1, 10)
    uav = SimulatedUAV(grid, energy_cost_model(), 29.0 * 3 * 9 + 100, 0)  # enough to reach the end, not back
    with pytest.raises(BudgetExceededError, match="return reserve"):
        uav.fly_to(9)
    assert uav.position == 0 and uav.distance_m == 0.0


def test_observers_see_every_plan_and_observation(small):
    model, truth = small

    class Log:
        def __init__(self):
            self.plans, self.seen, self.stops = [], [], []

        def on_plan(self, e):
            self.plans.append(e)

        def on_observation(self, e):
            self.seen.append(e)

        def on_stop(self, reason):
            self.stops.append(reason)

    log = Log()
    res = run_mission(truth, model, "replanning", "paper", 400.0, strategy_options={"n_goals": 4}, observers=[log])
    assert [e.plot for e in log.seen] == res.path
    assert log.stops == [res.summary["stop_reason"]]
    assert len(log.plans) >= res.summary["replans"] + 1
    assert all(e.step == i for i, e in enumerate(log.seen))


def test_journal_replay_refuses_another_truth(small, tmp_path):
    model, truth = small
    run_mission(truth, model, "replanning", "paper", 300.0, journal=tmp_path / "j.jsonl")
    contents = read_journal(tmp_path / "j.jsonl")
    other = truth.copy()
    other[0, 0] = (other[0, 0] + 1) % 4
    with pytest.raises(JournalMismatchError, match="truth"):
        run_mission(other, model, "replanning", "paper", 300.0, replay=contents)
    with pytest.raises(JournalMismatchError, match="other settings"):
        run_mission(truth, model, "replanning", "paper", 301.0, replay=contents)
    # the same mission replays to the same end
    again = run_mission(truth, model, "replanning", "paper", 300.0, replay=contents)
    assert again.path == [r["plot"] for r in contents.observations]


def test_resume_from_a_partial_journal_goes_on_identically(small, tmp_path):
    model, truth = small
    full = run_mission(truth, model, "replanning", "energy", 20_000.0, journal=tmp_path / "full.jsonl")
    contents = read_journal(tmp_path / "full.jsonl")
    for cut in (1, len(contents.observations) // 2, len(contents.observations) - 1):
        part = type(contents)(contents.header, contents.observations[:cut],
                              [p for p in contents.plans if p["step"] < cut])
        res = run_mission(truth, model, "replanning", "energy", 20_000.0, replay=part)
        assert res.path == full.path
        assert res.summary["energy_j"] == full.summary["energy_j"]
        assert res.summary["distance_m"] == full.summary["distance_m"]


def test_replay_hands_the_rest_of_the_plan_to_a_plan_following_vehicle(small):
    model, truth = small
    full = run_mission(truth, model, "replanning", "paper", 300.0, strategy_options={"n_goals": 6})
    records = [{"plot": r["plot"], "observed": r["observed"], "distance_m": r["distance_m"],
                "energy_j": r["energy_j"], "step": r["step"]} for r in full.trace[:3]]

    class Follower(SimulatedUAV):
        def __init__(self, *a):
            super().__init__(*a)
            self.plans = []

        def follow_plan(self, plots):
            self.plans.append(list(plots))

    uav = Follower(model.grid, paper_cost_model(), 300.0, full.launch)
    res = run_mission(truth, model, "replanning", "paper", 300.0, strategy_options={"n_goals": 6},
                      vehicle=uav, replay=records)
    assert res.path == full.path
    assert uav.plans and uav.plans[0][0] == full.path[3]  # the plan picks up after the replayed photos
    assert uav.distance_m == full.summary["distance_m"]


def test_a_replay_that_is_not_this_missions_is_refused(small):
    _model, _truth = small
    replay = Replay([{"plot": 5, "observed": 0, "distance_m": 0.0, "energy_j": 0.0, "step": 0}])
    with pytest.raises(JournalMismatchError):
        replay.current(6)


def test_every_library_error_is_a_fieldscout_error():
    import inspect

    import fieldscout.errors as errors

    classes = [c for _, c in inspect.getmembers(errors, inspect.isclass) if c.__module__ == errors.__name__]
    assert set(errors.__all__) == {c.__name__ for c in classes}
    for c in classes:
        assert issubclass(c, FieldscoutError) or issubclass(c, Warning), c


def test_sensors_pass_their_conformance_check(small):
    _model, truth = small
    check_sensor(TruthSensor(truth), 4, range(10))
    check_sensor(fs.mission.NoisySensor.symmetric(truth, 4, 0.2, seed=1), 4, range(10))


def test_compile_time_is_reported_apart_from_decisions(small):
    model, truth = small
    res = run_mission(truth, model, "replanning", "paper", 300.0)
    assert "compile_s" in res.summary and res.summary["compile_s"] >= 0.0
    assert res.summary["decision_ms_max"] < 2000


def test_a_learned_mission_resumes_with_exactly_the_same_priors(small, tmp_path):
    model, truth = small
    opts = {"n_goals": 4}
    full = run_mission(truth, model, "replanning", "energy", 25_000.0, learn=True, journal=tmp_path / "j.jsonl",
                       strategy_options=opts)
    contents = read_journal(tmp_path / "j.jsonl")
    assert len(contents.priors) >= 3, "the prior was hardly re-estimated"
    assert all(r["prior"]["name"] == "learned" for r in contents.priors)
    assert full.summary["prior"] == contents.priors[-1]["prior"] and full.summary["learn"] is True
    assert sum(row["prior"] is not None for row in full.trace) >= len(contents.priors) - 1
    # the end-of-flight re-estimation: the trace's last row is the map as landed, as in the summary
    assert contents.priors[-1]["final"]
    assert full.trace[-1]["prior"] == full.summary["prior"] and full.trace[-1]["ces"] == full.summary["ces"]
    for cut in (len(contents.observations) // 3, len(contents.observations) - 1):
        part = type(contents)(contents.header, contents.observations[:cut],
                              [p for p in contents.plans if p["step"] < cut],
                              [r for r in contents.priors if r["step"] <= cut and not r["final"]])
        resumed = run_mission(truth, model, "replanning", "energy", 25_000.0, learn=True, replay=part,
                              strategy_options=opts)
        assert resumed.path == full.path and resumed.summary["prior"] == full.summary["prior"]
        assert resumed.summary["ces"] == full.summary["ces"]
    # a journal whose priors differ from what this mission re-learns is not this mission's
    cut = len(contents.observations) // 2
    forged = [dict(r) for r in contents.priors if r["step"] <= cut and not r["final"]]
    forged[-1] = {**forged[-1], "prior": {**forged[-1]["prior"], "beta_t": 9.0}}
    part = type(contents)(contents.header, contents.observations[:cut],
                          [p for p in contents.plans if p["step"] < cut], forged)
    with pytest.raises(JournalMismatchError, match="prior"):
        run_mission(truth, model, "replanning", "energy", 25_000.0, learn=True, replay=part, strategy_options=opts)


def test_a_learned_mission_lands_with_the_map_averaged_over_the_couplings(small):
    """The landed map (summary, last trace row) is the last fit's averaged posterior over the
    photos flown, not the map at the couplings' mode; the mode's map is what the same knowledge
    lands with when the learner is told not to average."""
    from fieldscout.mission.knowledge import MapKnowledge, PriorLearner
    from fieldscout.quality import ces

    model, truth = small
    res = run_mission(truth, model, "replanning", "energy", 25_000.0, learn=True, strategy_options={"n_goals": 4})
    assert res.summary["map_couplings_averaged"] > 1
    photos = dict(zip(res.path, (row["observed"] for row in res.trace), strict=True))
    maps = {}
    for average in (True, False):
        knowledge = MapKnowledge(model, PriorLearner(average_map=average))
        for plot, seen in photos.items():
            knowledge.observe(plot, seen, None)
        knowledge.relearn(force=True)
        assert knowledge.land() == (res.summary["map_couplings_averaged"] if average else 0)
        maps[average] = knowledge.posterior.map()
    assert round(ces(maps[True].reshape(truth.shape), truth), 6) == res.summary["ces"] == res.trace[-1]["ces"]
    mode = knowledge.learner.last.model.posterior(photos).map()
    assert np.array_equal(maps[False], mode)
    fixed = run_mission(truth, model, "replanning", "energy", 25_000.0, strategy_options={"n_goals": 4})
    assert "map_couplings_averaged" not in fixed.summary


def test_learning_lifts_a_real_survey_field_above_its_commonest_class():
    from fieldscout.fields import builtin

    truth = builtin("weeds").classes[0].astype(np.int64)
    model = fs.mrf.m1(fs.FieldGrid(*truth.shape))
    share = np.bincount(truth.ravel()).max() / truth.size
    fixed = run_mission(truth, model, "lattice", "energy", 60_000.0)
    learned = run_mission(truth, model, "lattice", "energy", 60_000.0, learn=True)
    assert fixed.summary["ces"] < share < learned.summary["ces"]


def test_resume_takes_the_journals_path(tmp_path):
    model = fs.mrf.m1(fs.FieldGrid(5, 6))
    truth = model.sample(1, seed=4)[0]
    mission = fs.Mission("replanning", budget=120, seed=2)
    full = mission.fly(model, truth, journal=tmp_path / "j.jsonl")
    again = mission.fly(model, truth, resume=tmp_path / "j.jsonl")
    assert again.path == full.path
    assert mission.fly(model, truth, resume=str(tmp_path / "j.jsonl")).path == full.path
    with pytest.raises(fs.InputError, match="resume takes a journal"):
        mission.fly(model, truth, resume=[{"a": 1}])
    with pytest.raises(fs.InputError, match="seed must be an integer >= 0"):
        model.sample(1, seed=-1)


def test_a_journal_with_a_repeated_or_missing_photo_says_which(tmp_path):
    grid = fs.FieldGrid(4, 5)
    model = fs.mrf.m1(grid)
    truth = model.sample(1, seed=2)[0]
    run_mission(truth, model, "lattice", "paper", 60.0, journal=tmp_path / "j.jsonl")
    lines = (tmp_path / "j.jsonl").read_text().splitlines()
    photos = [i for i, line in enumerate(lines) if '"observation"' in line]
    for edited, says in (([*lines[:photos[2]], lines[photos[1]], *lines[photos[2]:]], "repeats step 1"),
                         (lines[:photos[1]] + lines[photos[1] + 1:], "is step 2, not 1")):
        (tmp_path / "e.jsonl").write_text("\n".join(edited) + "\n")
        with pytest.raises(fs.InputError, match=says):
            read_journal(tmp_path / "e.jsonl")
