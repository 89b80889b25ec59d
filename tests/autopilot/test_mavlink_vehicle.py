"""MavlinkVehicle against the strict emulator: whole replanning missions on both personalities,
and one test per fault of the live link (issue: "a real copter refuses today's live missions")."""

import itertools
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

import fieldscout as fs
from fieldscout.autopilot import MissionItem
from fieldscout.autopilot.emulator import Faults
from fieldscout.errors import (
    AutopilotRefusedError,
    BudgetExceededError,
    LinkLostError,
    PreflightError,
    VehicleError,
)
from fieldscout.geo import geodesic_m
from fieldscout.mission import check_vehicle, paper_cost_model, read_journal, run_mission
from fieldscout.mission.mavlink_vehicle import MavlinkVehicle

from .conftest import emulated, home_of, true_errors, vehicle

PERSONALITIES = ["ardupilot-copter", "px4"]
RESERVE = paper_cost_model(return_to_launch=True)  # a live mission plans with the way home kept


def survey(field, launch, *, personality="ardupilot-copter", faults=None, budget=120.0, seed=4, journal=None,
           emulator=None, **options):
    """Fly a replanning mission over the field; return (result, vehicle, emulator)."""
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=seed)[0]
    with emulated(field, launch, personality, faults=faults, **(emulator or {})) as (emu, link):
        with vehicle(link, field, launch, RESERVE, budget, **options) as uav:
            res = run_mission(truth, model, "replanning", RESERVE, budget, launch=launch, vehicle=uav,
                              strategy_options={"n_goals": 5}, journal=journal, header={} if journal else None)
        assert emu.wait(lambda e: e.landed and not e.armed, 30), "the vehicle did not land after the mission"
    return res, uav, emu


def straight_m(field, launch, path):
    return sum(float(field.grid.distance_m(a, b, "euclidean")) for a, b in itertools.pairwise([launch, *path]))


def assert_photos_true(emu, field, uav, res):
    """Every photo was booked at a plot the vehicle really held over, one per observation."""
    assert [a.plot for a in uav.arrivals] == res.path
    errors = true_errors(emu, field, uav.arrivals)
    assert max(errors) <= uav.tolerance_m, errors


def commands(emu, command):
    return [r for c, r in emu.commands if c == command]


# ------------------------------------------------------------------------------ whole missions
@pytest.mark.parametrize("personality", PERSONALITIES)
def test_a_replanning_mission_takes_off_surveys_replans_and_lands(field, launch, personality, tmp_path):
    res, uav, emu = survey(field, launch, personality=personality, journal=tmp_path / "journal.jsonl")
    s = res.summary
    assert s["observations"] >= 5 and all(field.mask[p] for p in res.path)
    assert s["replans"] >= 1 and uav.uploads >= 2 and emu.uploads[0] == uav.uploads  # re-uploaded on replan
    first, *later = emu.mission_log
    if personality == "px4":  # no home item; the takeoff first
        assert first[0].command == mav.MAV_CMD_NAV_TAKEOFF
    else:  # home at seq 0 (overwritten with the vehicle's own on arming), then the takeoff
        assert first[0].command == mav.MAV_CMD_NAV_WAYPOINT and first[0].frame == mav.MAV_FRAME_GLOBAL_INT
        assert abs(first[0].alt - 152.0) < 0.01 and first[1].command == mav.MAV_CMD_NAV_TAKEOFF
    assert all(it.command != mav.MAV_CMD_NAV_TAKEOFF for m in later for it in m)  # in flight: no takeoff
    assert all(m[-1].command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH for m in emu.mission_log)
    # fence and rally uploaded once, with their own mission types; no breach; every plot inside
    assert emu.uploads[mav.MAV_MISSION_TYPE_FENCE] == 1 and emu.uploads[mav.MAV_MISSION_TYPE_RALLY] == 1
    assert emu.fence_breaches == 0
    assert all(emu._inside_fence(lat, lon) for lon, lat in field.centres_lonlat(np.asarray(res.path)))
    # the autopilot was put in a mode that arms, armed, then started
    assert commands(emu, mav.MAV_CMD_COMPONENT_ARM_DISARM) == [mav.MAV_RESULT_ACCEPTED]
    order = [c for c, _ in emu.commands if c in (mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_COMPONENT_ARM_DISARM,
                                                 mav.MAV_CMD_MISSION_START)]
    assert order.index(mav.MAV_CMD_COMPONENT_ARM_DISARM) > order.index(mav.MAV_CMD_DO_SET_MODE)
    assert_photos_true(emu, field, uav, res)
    assert len(emu.photos) >= s["observations"]  # the camera item fired at each plot
    # returned and landed at home; the distance is what was flown, within the budget
    home = home_of(field, launch)
    assert float(geodesic_m(*emu.lat_lon, home[0], home[1])) < 1.0
    assert commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == [mav.MAV_RESULT_ACCEPTED]
    assert 0.95 * straight_m(field, launch, res.path) <= uav.distance_m <= 120.0 + 1e-6
    assert len(read_journal(tmp_path / "journal.jsonl").observations) == s["observations"]


@pytest.mark.parametrize("personality", PERSONALITIES)
def test_a_mission_without_takeoff_is_refused_from_the_ground(field, launch, personality, monkeypatch):
    """The builder's takeoff=False from the ground: ArduCopter's ModeAuto::init refuses AUTO ("Auto:
    Missing Takeoff Cmd"); PX4 with a takeoff required (MIS_TKO_LAND_REQ) refuses mission mode."""
    build = MavlinkVehicle._build
    monkeypatch.setattr(MavlinkVehicle, "_build", lambda self, plots, takeoff: build(self, plots, False))
    with emulated(field, launch, personality, px4_takeoff_required=True) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0) as uav:
            plot = int(np.flatnonzero(field.mask)[0])
            with pytest.raises(AutopilotRefusedError, match="Missing Takeoff Cmd" if personality != "px4"
                               else "takeoff item required"):
                uav.follow_plan([plot])
            assert emu.landed and emu.mode == ("AUTO.LOITER" if personality == "px4" else "GUIDED")


def test_check_vehicle_conformance_against_the_emulator(field, launch):
    with emulated(field, launch) as (emu, link), vehicle(link, field, launch, RESERVE, 200.0) as uav:
        check_vehicle(uav, field.grid)
    assert emu.wait(lambda e: e.landed and not e.armed, 30)


# ------------------------------------------------------------------------ faults of the link
def test_late_reached_messages_do_not_book_photos(field, launch):
    res, uav, emu = survey(field, launch, faults=Faults(delay_reached_s=3.0))
    assert res.summary["observations"] >= 5
    assert_photos_true(emu, field, uav, res)


def test_duplicated_reached_messages_do_not_book_photos(field, launch):
    res, uav, emu = survey(field, launch, faults=Faults(duplicate_reached_s=4.0))
    assert res.summary["observations"] >= 5
    assert_photos_true(emu, field, uav, res)


def test_reordered_and_duplicated_messages(field, launch):
    res, uav, emu = survey(field, launch, faults=Faults(reorder=0.15, duplicate=0.1, seed=3))
    assert res.summary["observations"] >= 5
    assert_photos_true(emu, field, uav, res)


def test_another_system_on_the_link_is_not_the_vehicle(field, launch):
    """A second system 6.7 km away reporting positions and reached items: no phantom flight."""
    res, uav, emu = survey(field, launch, faults=Faults(foreign_system=True))
    assert uav.foreign_messages > 100 and res.summary["observations"] >= 5
    assert uav.distance_m <= 120.0 + 1e-6 and uav.distance_m >= 0.95 * straight_m(field, launch, res.path)
    assert_photos_true(emu, field, uav, res)


def test_two_autopilots_on_one_link_need_a_target_system(field, launch):
    with emulated(field, launch, faults=Faults(foreign_from_start=True)) as (_, link):
        with pytest.raises(PreflightError, match="more than one autopilot"):
            vehicle(link, field, launch, RESERVE, 120.0, discover_s=1.0)
    with emulated(field, launch, faults=Faults(foreign_from_start=True)) as (_, link):
        with vehicle(link, field, launch, RESERVE, 120.0, discover_s=1.0, target_system=1) as uav:
            assert uav.target == (1, 1)


def test_a_zero_zero_fix_is_not_flown(field, launch):
    """One (0, 0) fix counted 4,850 km and ended the mission without a return."""
    res, uav, emu = survey(field, launch, faults=Faults(zero_fix_at=(150, 250)))
    assert uav.rejected_fixes >= 2
    assert uav.distance_m <= 120.0 + 1e-6 and res.summary["observations"] >= 5
    assert commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == [mav.MAV_RESULT_ACCEPTED]


def test_a_gps_glitch_is_not_flown(field, launch):
    res, uav, emu = survey(field, launch, faults=Faults(glitch_at=(200,), glitch_len=5, glitch_m=500.0))
    assert uav.rejected_fixes >= 5
    assert uav.distance_m <= 120.0 + 1e-6 and res.summary["observations"] >= 5
    assert_photos_true(emu, field, uav, res)


def test_a_lost_reached_is_recovered_from_the_position(field, launch):
    """One lost MISSION_ITEM_REACHED stalled the mission for 600 s, then aborted it."""
    t0 = time.monotonic()
    res, uav, emu = survey(field, launch, faults=Faults(lose_reached=(2, 5)))
    assert time.monotonic() - t0 < 60
    assert sum(a.confirmed_by == "current" for a in uav.arrivals) >= 1
    assert_photos_true(emu, field, uav, res)


def test_the_mission_ends_with_a_return_and_a_landing(field, launch):
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=2)[0]
    with emulated(field, launch) as (emu, link):
        uav = vehicle(link, field, launch, RESERVE, 60.0)
        run_mission(truth, model, "greedy", RESERVE, 60.0, launch=launch, vehicle=uav)
        assert emu.armed and not emu.landed  # the loop is done; the vehicle still hovers
        uav.close()  # the end of the mission: RTL, acknowledged, and the landing waited for
        assert commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == [mav.MAV_RESULT_ACCEPTED]
        assert emu.landed and not emu.armed


def test_a_denied_rtl_is_retried(field, launch):
    _, _, emu = survey(field, launch, faults=Faults(deny_rtl=2), budget=60.0)
    assert emu.rtl_denied == 2 and commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)[-1] == mav.MAV_RESULT_ACCEPTED


def test_an_rtl_denied_for_good_raises_and_names_the_result(field, launch):
    with emulated(field, launch, faults=Faults(deny_rtl=-1)) as (emu, link):
        uav = vehicle(link, field, launch, RESERVE, 200.0, retries=2)
        uav.follow_plan([int(np.flatnonzero(field.mask)[5])])
        with pytest.raises(AutopilotRefusedError, match=r"MAV_RESULT_DENIED.*RTL refused"):
            uav.return_to_launch()
        emu.faults.deny_rtl = 0
        uav.close()
        assert emu.landed


def test_the_return_reserve_is_kept_under_the_paper_model(field, launch):
    """The paper cost model keeps no return reserve: a live vehicle must (issue: 2.65 m of budget
    left, 15 m from home)."""
    far = int(max(np.flatnonzero(field.mask), key=lambda p: field.grid.distance_m(launch, p, "manhattan")))
    leg = float(field.grid.distance_m(launch, far, "manhattan"))
    with emulated(field, launch) as (emu, link):
        with vehicle(link, field, launch, paper_cost_model(), 1.5 * leg) as uav:  # the leg fits, not the way home
            uav.follow_plan([int(np.flatnonzero(field.mask)[0])])
            with pytest.raises(BudgetExceededError, match="return"):
                uav.fly_to(far)
            assert emu.mode == "RTL"
        assert emu.wait(lambda e: e.landed, 30)


def test_a_rejected_upload_names_the_result(field, launch):
    with emulated(field, launch, faults=Faults(reject_upload={1: mav.MAV_MISSION_NO_SPACE})) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0) as uav:
            t0 = time.monotonic()
            with pytest.raises(AutopilotRefusedError, match="mission upload: MAV_MISSION_NO_SPACE"):
                uav.follow_plan([int(np.flatnonzero(field.mask)[0])])
            assert time.monotonic() - t0 < 10
        assert not emu.armed


def test_an_item_the_autopilot_cannot_store_names_the_result(field, launch):
    with emulated(field, launch) as (_, link), vehicle(link, field, launch, RESERVE, 120.0) as uav:
        bad = [MissionItem(0, mav.MAV_FRAME_GLOBAL_INT, mav.MAV_CMD_NAV_WAYPOINT, x=43.6, y=1.45),
               MissionItem(1, mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT, x=1.0, y=2.0, z=-20.0)]
        with pytest.raises(AutopilotRefusedError, match="MAV_MISSION_UNSUPPORTED_FRAME at item 1"):
            uav._upload_items(bad, mav.MAV_MISSION_TYPE_MISSION, "mission")


@pytest.mark.parametrize(("personality", "told"), [("ardupilot-copter", None), ("px4", 11)])
def test_a_plan_longer_than_the_autopilot_stores_is_flown_in_windows(field, launch, personality, told):
    """ArduPilot without SD-card mission storage holds about 700 items; a default 4500 m plan over a
    hectare has over 1000. Refused with NO_SPACE (or told the limit), the vehicle uploads the plan
    window by window and flies the plan the simulator flies."""
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=5)[0]
    planned = run_mission(truth, model, "lattice", RESERVE, 120.0, launch=launch).path
    with emulated(field, launch, personality, max_items=12) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0, max_items=told) as uav:
            res = run_mission(truth, model, "lattice", RESERVE, 120.0, launch=launch, vehicle=uav)
        assert emu.wait(lambda e: e.landed and not e.armed, 30)
    # the simulator's plan, but a real flight runs a metre or two longer (the vehicle's own track),
    # which can leave the last photo of a budget-tight plan unaffordable
    assert res.path == planned[:len(res.path)] and len(res.path) >= max(12, len(planned) - 1)
    assert uav.max_items == (12 if told is None else told)
    assert len(emu.mission_log) >= 3 and all(len(m) <= uav.max_items for m in emu.mission_log)
    assert all(m[-1].command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH for m in emu.mission_log)  # each window ends home
    assert_photos_true(emu, field, uav, res)


def _detour_m(field, launch, res):
    """Metres flown beyond the straight way between consecutive photos (and from the launch)."""
    legs = np.diff([0.0, *[row["distance_m"] for row in res.trace]])
    straight = [float(field.grid.distance_m(a, b, "euclidean")) for a, b in itertools.pairwise([launch, *res.path])]
    return float(np.sum(np.maximum(legs - np.asarray(straight) - 1.0, 0.0)))


@pytest.mark.parametrize("personality", PERSONALITIES)
def test_the_vehicle_holds_while_a_long_replan_goes_up(field, launch, personality, monkeypatch):
    """An autopilot flies on along the old plan during an upload and then back: on the emulator
    (a few seconds of vehicle time for a hundred items) that cost tens of metres a replan.
    Held in place (GUIDED / AUTO.LOITER) it flies only the way between its photos."""
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=3)[0]

    def fly(hold):
        if not hold:
            monkeypatch.setattr(MavlinkVehicle, "_upload_s", lambda self, n: 0.0)
        with emulated(field, launch, personality, rate_hz=50.0) as (emu, link):
            with vehicle(link, field, launch, RESERVE, 150.0) as uav:
                res = run_mission(truth, model, "survey", RESERVE, 150.0, launch=launch, vehicle=uav)
            assert emu.wait(lambda e: e.landed and not e.armed, 30)
        assert_photos_true(emu, field, uav, res)
        return res, uav

    held, uav = fly(hold=True)
    assert held.summary["replans"] >= 1 and uav.upload_holds >= 1
    # a hold's stop and start cost a metre or two at the emulator's 10x time (1.6 m measured on a
    # quiet machine, 30 m once with both cores busy: the emulator's steps grow); an upload flown
    # through costs tens of metres (86 m quiet, 52 m once under CI load)
    assert _detour_m(field, launch, held) <= 45.0, [round(r["distance_m"], 1) for r in held.trace]
    if personality == "ardupilot-copter":  # the same mission not held: the test can fail
        flown_on, uav = fly(hold=False)
        assert uav.upload_holds == 0 and _detour_m(field, launch, flown_on) > 20.0


def test_the_vehicle_holds_while_a_slow_replan_is_computed(field, launch, monkeypatch):
    """On a slow companion computer a re-plan takes seconds, and the vehicle flies on along the
    old plan meanwhile (and back). From the second re-plan on (the first one's time is the
    forecast) it holds where it is instead."""
    import fieldscout.mission.mavlink_vehicle as mv
    from fieldscout.strategies.survey import Survey

    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=3)[0]
    plan = Survey.next_plots

    def slow_next_plots(self, view):
        if self.replans:
            time.sleep(0.3)  # 3 s of the emulator's time: 15 m of flight at its 5 m/s
        return plan(self, view)

    monkeypatch.setattr(Survey, "next_plots", slow_next_plots)

    def fly():
        with emulated(field, launch, rate_hz=50.0) as (emu, link):
            with vehicle(link, field, launch, RESERVE, 150.0) as uav:
                res = run_mission(truth, model, "survey", RESERVE, 100.0, launch=launch, vehicle=uav)
            assert emu.wait(lambda e: e.landed and not e.armed, 30)
        assert_photos_true(emu, field, uav, res)
        return res, uav, _detour_m(field, launch, res)

    res, uav, held = fly()
    assert res.summary["replans"] >= 3 and uav.replan_holds >= res.summary["replans"] - 2
    monkeypatch.setattr(mv, "REPLAN_HOLD_S", float("inf"))  # the same mission flown on: the test can fail
    res, uav, flown_on = fly()
    assert uav.replan_holds == 0
    assert held < 0.5 * flown_on, (held, flown_on)


def test_a_plan_of_one_plot_the_autopilot_cannot_store_is_refused(field, launch):
    with emulated(field, launch, max_items=3) as (_, link), \
            vehicle(link, field, launch, RESERVE, 120.0, fence="none") as uav:
        with pytest.raises(AutopilotRefusedError, match="at most 3 mission items and a plan of one plot needs"):
            uav.follow_plan([int(p) for p in np.flatnonzero(field.mask)[:4]])


def test_packet_loss_both_ways_is_survived(field, launch):
    res, uav, emu = survey(field, launch, faults=Faults(loss=0.05, loss_in=0.05, drop_first_count=True, seed=7))
    assert uav.resends >= 1 and res.summary["observations"] >= 4
    assert_photos_true(emu, field, uav, res)


def test_low_battery_sends_the_vehicle_home_and_the_map_is_made_of_the_photos_taken(field, launch):
    res, uav, emu = survey(field, launch, budget=400.0,
                           emulator={"battery_pct": 65.0, "battery_drain_pct_per_min": 60.0})
    assert res.summary["stop_reason"].startswith("the vehicle was sent home: battery at")
    assert res.summary["observations"] >= 1 and res.summary["observations"] == len(uav.arrivals)
    assert res.summary["distance_m"] < 400.0 - 50.0  # well short of the budget
    assert commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH)  # sent home, then landed (survey checks it)
    assert_photos_true(emu, field, uav, res)


# ------------------------------------------------------------------- lost link and resume
def test_a_lost_link_raises_sends_rtl_when_it_comes_back_and_keeps_the_journal(field, launch, tmp_path):
    faults = Faults(silent_after_reached=8, silent_for_s=2.0)
    with pytest.raises(LinkLostError, match="came back and the vehicle is returning"):
        survey(field, launch, faults=faults, journal=tmp_path / "journal.jsonl", link_timeout_s=1.0,
               link_recover_s=10.0)
    records = read_journal(tmp_path / "journal.jsonl").observations
    assert 1 <= len(records) <= 8


def test_a_resumed_mission_continues_where_it_stopped(field, launch, tmp_path):
    journal = tmp_path / "journal.jsonl"
    with pytest.raises(LinkLostError, match="did not come back"):
        survey(field, launch, faults=Faults(silent_after_reached=10), journal=journal, link_timeout_s=1.0,
               link_recover_s=0.5, budget=150.0)
    done = read_journal(journal)
    k = len(done.observations)
    assert k >= 1
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=4)[0]
    with emulated(field, launch) as (emu, link):  # a fresh vehicle on the ground at home
        with vehicle(link, field, launch, RESERVE, 150.0) as uav:
            res = run_mission(truth, model, "replanning", RESERVE, 150.0, launch=launch, vehicle=uav,
                              strategy_options={"n_goals": 5}, journal=journal, replay=done)
        assert emu.wait(lambda e: e.landed and not e.armed, 30)
    assert res.path[:k] == [r["plot"] for r in done.observations]
    assert len(res.path) > k
    # the replay handed the rest of the interrupted plan to the vehicle: its first upload
    last_plan = done.plans[-1]["plots"]
    seen = set(res.path[:k])
    if res.path[k - 1] in last_plan:  # handed over: the rest of the plan being flown
        last_plan = last_plan[last_plan.index(res.path[k - 1]) + 1:]
    rest = [p for p in last_plan if p not in seen]  # (else the plan made after the last photo)
    centres = field.centres_lonlat(np.arange(field.grid.n_plots))
    uploaded = [int(np.argmin(np.hypot(centres[:, 0] - it.lon, centres[:, 1] - it.lat)))
                for it in emu.mission_log[0] if it.command == mav.MAV_CMD_NAV_WAYPOINT and it.seq > 0]
    assert rest and uploaded == rest
    assert read_journal(journal).observations[:k] == done.observations


# ------------------------------------------------------------------------- pre-flight, pilot
def test_preflight_refuses_without_a_3d_fix(field, launch):
    with emulated(field, launch, gps_fix_type=1) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0, preflight_timeout_s=1.0) as uav:
            with pytest.raises(PreflightError, match="no 3D GPS fix"):
                uav.follow_plan([int(np.flatnonzero(field.mask)[0])])
        assert not emu.armed


def test_preflight_refuses_a_home_far_from_the_launch_plot(field, launch):
    lat, lon, alt = home_of(field, launch)
    with emulated(field, launch, home=(lat + 0.01, lon, alt)) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0) as uav:
            with pytest.raises(PreflightError, match="m from the launch plot"):
                uav.follow_plan([int(np.flatnonzero(field.mask)[0])])
        assert not emu.armed


def test_the_pilot_arms_when_fieldscout_does_not(field, launch):
    with emulated(field, launch) as (emu, link):
        with vehicle(link, field, launch, RESERVE, 120.0, arm=False, arm_wait_s=1.0) as uav:
            with pytest.raises(PreflightError, match="not armed"):
                uav.follow_plan([int(np.flatnonzero(field.mask)[0])])
    with emulated(field, launch) as (emu, link):
        emu.pilot("mode", "LOITER")
        threading.Timer(0.5, emu.pilot, ("arm",)).start()
        with vehicle(link, field, launch, RESERVE, 120.0, arm=False, arm_wait_s=30.0) as uav:
            uav.follow_plan([int(p) for p in np.flatnonzero(field.mask)[:3]])
            uav.fly_to(uav._upload.plots[0])
        assert commands(emu, mav.MAV_CMD_COMPONENT_ARM_DISARM) == []  # fieldscout never armed it
        assert emu.wait(lambda e: e.landed, 30)


def test_the_pilot_taking_over_stops_fieldscout(field, launch):
    with emulated(field, launch) as (emu, link):
        uav = vehicle(link, field, launch, RESERVE, 200.0)
        plots = [int(p) for p in np.flatnonzero(field.mask)[::7][:6]]
        uav.follow_plan(plots)
        uav.fly_to(plots[0])
        emu.pilot("mode", "LOITER")
        with pytest.raises(VehicleError, match="the pilot has it"):
            for p in plots[1:]:
                uav.fly_to(p)
        assert emu.wait(lambda e: e.mode == "LOITER", 5)
        for again in (lambda: uav.fly_to(plots[-1]), lambda: uav.follow_plan(plots[3:])):  # a skip, a replan
            with pytest.raises(VehicleError, match="the pilot has the vehicle"):
                again()
        uav.close()
        assert commands(emu, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH) == []  # no fight over the controls
        assert commands(emu, mav.MAV_CMD_MISSION_START) == [mav.MAV_RESULT_ACCEPTED]
        assert emu.mode == "LOITER" and emu.armed
