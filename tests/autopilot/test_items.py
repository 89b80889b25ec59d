"""The mission-item builder against the rules of each autopilot (sources cited in
fieldscout.autopilot.items)."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from fieldscout.autopilot import (
    AUTOPILOTS,
    Autopilot,
    autopilot_from_heartbeat,
    build_mission,
    fence_items,
    rally_items,
    resolve_autopilot,
    survey_seqs,
)
from fieldscout.errors import InputError

LAT = [43.6000, 43.6003, 43.6006]
LON = [1.4500, 1.4503, 1.4499]
HOME = (43.6001, 1.4501, 152.5)
POSITIONAL = {mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND}


def build(autopilot, **kw):
    return build_mission(LAT, LON, home=HOME, autopilot=autopilot, **kw)


@pytest.mark.parametrize("autopilot", AUTOPILOTS)
@pytest.mark.parametrize("int_frames", [False, True])
def test_items_per_personality(autopilot, int_frames):
    ap = resolve_autopilot(autopilot)
    items = build(ap, int_frames=int_frames)
    rel = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT if int_frames else mav.MAV_FRAME_GLOBAL_RELATIVE_ALT
    assert [it.seq for it in items] == list(range(len(items)))
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    assert all(it.mission_type == mav.MAV_MISSION_TYPE_MISSION and it.autocontinue == 1 for it in items)
    body = items
    if ap.home_at_seq0:  # ArduPilot: seq 0 is home, AMSL, absolute frame
        home = items[0]
        assert home.role == "home" and home.command == mav.MAV_CMD_NAV_WAYPOINT
        assert home.frame == (mav.MAV_FRAME_GLOBAL_INT if int_frames else mav.MAV_FRAME_GLOBAL)
        assert (home.x, home.y, home.z) == HOME
        body = items[1:]
    else:
        assert all(it.role != "home" for it in items)
    # takeoff first (AP_Mission::starts_with_takeoff_cmd looks from seq 1; PX4 from seq 0), to the
    # survey altitude, above the launch point
    takeoff = body[0]
    assert takeoff.command == mav.MAV_CMD_NAV_TAKEOFF and takeoff.z == 20.0 and takeoff.frame == rel
    assert (takeoff.x, takeoff.y) == HOME[:2]
    assert body[-1].command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
    for it in items:
        if it.command in POSITIONAL and it.role != "home":
            assert it.frame == rel
        elif it.role != "home":
            assert it.frame == mav.MAV_FRAME_MISSION
    survey = [it for it in items if it.role == "survey"]
    assert [(it.x, it.y) for it in survey] == list(zip(LAT, LON, strict=True))
    assert survey_seqs(items) == [it.seq for it in survey]
    # one trigger after each survey waypoint, the personality's own
    camera = {Autopilot.PX4: mav.MAV_CMD_IMAGE_START_CAPTURE}.get(ap, mav.MAV_CMD_DO_DIGICAM_CONTROL)
    for s in survey_seqs(items):
        assert items[s + 1].command == camera and items[s + 1].role == "camera"


def test_observation_details():
    copter = build("ardupilot-copter", hold_s=2.2)
    wp = next(it for it in copter if it.role == "survey")
    assert wp.param1 == 3.0  # ArduCopter keeps whole seconds: rounded up, never less settle time
    shot = copter[survey_seqs(copter)[0] + 1]
    assert shot.x == 1.0 and shot.x_int == 1  # DIGICAM param5 = 1: shoot; unscaled in MAV_FRAME_MISSION

    plane = build("ardupilot-plane", hold_s=4.0, takeoff_pitch_deg=12.0)
    assert plane[1].param1 == 12.0  # NAV_TAKEOFF minimum pitch
    assert all(it.param1 == 0 for it in plane if it.role == "survey")  # a plane cannot hold

    px4 = build("px4", hold_s=2.2)
    wp = next(it for it in px4 if it.role == "survey")
    assert wp.param1 == pytest.approx(2.2) and math.isnan(wp.param4)  # decimal hold; NaN keeps the yaw mode
    shots = [it for it in px4 if it.role == "camera"]
    assert [(it.param1, it.param2, it.param3) for it in shots] == [(0.0, 0.0, 1.0)] * 3  # one image each
    assert [it.param4 for it in shots] == [1.0, 2.0, 3.0]


def test_camera_and_return_options():
    assert not [it for it in build("ardupilot-copter", camera="none") if it.role == "camera"]
    assert {it.command for it in build("px4", camera="digicam") if it.role == "camera"} == {
        mav.MAV_CMD_DO_DIGICAM_CONTROL}
    for ap in ("ardupilot-copter", "px4"):
        items = build(ap, return_mode="land")
        over, land = items[-2:]
        assert over.command == mav.MAV_CMD_NAV_WAYPOINT and (over.x, over.y, over.z) == (*HOME[:2], 20.0)
        assert land.command == mav.MAV_CMD_NAV_LAND and (land.x, land.y, land.z) == (*HOME[:2], 0.0)
    with pytest.raises(InputError, match="landing approach"):
        build("ardupilot-plane", return_mode="land")
    airborne = build("px4", takeoff=False)  # a replan uploaded in flight
    assert airborne[0].role == "survey" and airborne[0].current == 1
    assert [it.role for it in build("ardupilot-copter", takeoff=False)[:2]] == ["home", "survey"]


@pytest.mark.parametrize(("kwargs", "needle"), [
    ({"autopilot": "inav"}, "unknown autopilot"),
    ({"camera": "flash"}, "camera action"),
    ({"return_mode": "hover"}, "return mode"),
    ({"altitude_m": 0.0}, "altitude_m"),
    ({"altitude_m": float("nan")}, "altitude_m"),
    ({"hold_s": -1.0}, "hold_s"),
    ({"home": (43.6, 1.45)}, "home"),
    ({"home": (43.6, 1.45, float("inf"))}, "home altitude"),
    ({"home": (143.6, 1.45, 0.0)}, "home"),
])
def test_bad_options_are_named(kwargs, needle):
    args = {"home": HOME, "autopilot": "px4", **kwargs}
    with pytest.raises(InputError, match=needle):
        build_mission(LAT, LON, **args)


@pytest.mark.parametrize(("lat", "lon"), [([43.6, 91.0], [1.0, 1.0]), ([43.6], [1.0, 2.0]), (["a"], [1.0]),
                                          ([np.nan], [1.0])])
def test_bad_points_are_named(lat, lon):
    with pytest.raises(InputError, match="survey points"):
        build_mission(lat, lon, home=HOME, autopilot="ardupilot-copter")


def test_items_pack_as_mission_item_int():
    """The live upload sends each item as MISSION_ITEM_INT: the fields must fit the message."""
    link = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    for it in build("ardupilot-copter"):
        msg = mav.MAVLink_mission_item_int_message(*it.mission_item_int_args(1, 1))
        back = link.decode(bytearray(msg.pack(link)))
        assert (back.seq, back.frame, back.command, back.mission_type) == (it.seq, it.frame, it.command, 0)
        if it.is_global:
            assert back.x == round(it.x * 1e7) and back.y == round(it.y * 1e7)
            assert back.z == pytest.approx(it.z, abs=1e-4)


def test_fence_and_rally_items():
    ccw = ([43.600, 43.600, 43.601, 43.601, 43.600], [1.450, 1.451, 1.451, 1.450, 1.450])  # closed, CCW
    items = fence_items([ccw, ccw], exclusion=[False, True], int_frames=True)
    assert len(items) == 8 and [it.seq for it in items] == list(range(8))
    assert all(it.mission_type == mav.MAV_MISSION_TYPE_FENCE and it.param1 == 4 and it.current == 0 for it in items)
    assert {it.command for it in items[:4]} == {mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION}
    assert {it.command for it in items[4:]} == {mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
    assert all(it.frame == mav.MAV_FRAME_GLOBAL_INT for it in items)
    lat, lon = np.array([it.x for it in items[:4]]), np.array([it.y for it in items[:4]])
    area = np.dot(lon, np.roll(lat, -1)) - np.dot(lat, np.roll(lon, -1))
    assert area < 0  # clockwise, as QGroundControl's plan format asks
    with pytest.raises(InputError, match="at least 3 vertices"):
        fence_items([([43.6, 43.7], [1.4, 1.5])])
    with pytest.raises(InputError, match="exclusion flags"):
        fence_items([ccw], exclusion=[True, False])

    rally = rally_items([43.6, 43.601], [1.45, 1.451], altitude_m=30.0)
    assert [(it.command, it.mission_type, it.frame, it.z) for it in rally] == [
        (mav.MAV_CMD_NAV_RALLY_POINT, mav.MAV_MISSION_TYPE_RALLY, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, 30.0)] * 2


@pytest.mark.parametrize(("autopilot", "mav_type", "expected"), [
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_QUADROTOR, "ardupilot-copter"),
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_HEXAROTOR, "ardupilot-copter"),
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_FIXED_WING, "ardupilot-plane"),
    (mav.MAV_AUTOPILOT_PX4, mav.MAV_TYPE_QUADROTOR, "px4"),
    (mav.MAV_AUTOPILOT_PX4, mav.MAV_TYPE_FIXED_WING, None),
    (mav.MAV_AUTOPILOT_ARDUPILOTMEGA, mav.MAV_TYPE_GROUND_ROVER, None),
    (mav.MAV_AUTOPILOT_GENERIC, mav.MAV_TYPE_QUADROTOR, None),
])
def test_personality_from_heartbeat(autopilot, mav_type, expected):
    if expected is None:
        with pytest.raises(InputError, match="no mission personality"):
            autopilot_from_heartbeat(autopilot, mav_type)
    else:
        ap = autopilot_from_heartbeat(autopilot, mav_type)
        assert ap.value == expected and ap.mav_autopilot == autopilot
