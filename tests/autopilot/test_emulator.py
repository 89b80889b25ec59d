"""The emulator enforces the autopilots' documented rules (sources in fieldscout.autopilot.emulator),
checked with a bare pymavlink ground station."""

import time

import pytest
from pymavlink.dialects.v20 import common as mav

from fieldscout.autopilot import build_mission
from fieldscout.autopilot.emulator import Emulator, free_udp_port
from fieldscout.autopilot.link import mavlink2_connection
from fieldscout.errors import InputError

HOME = (43.6, 1.45, 152.0)
SURVEY = ([43.6002, 43.6003], [1.4502, 1.4501])


class GCS:
    """A minimal ground station: send, and wait for the answer of one kind."""

    def __init__(self, personality, **kw):
        self.port = free_udp_port()
        self.emu = Emulator(self.port, HOME, personality=personality, time_scale=10.0, rate_hz=200.0, **kw)
        self.emu.start()
        self.link = mavlink2_connection(f"udpin:127.0.0.1:{self.port}", source_system=255, source_component=190)
        assert self.wait("HEARTBEAT") is not None

    def wait(self, kind, timeout=5.0, match=lambda m: True):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.link.recv_match(type=kind, blocking=True, timeout=0.1)
            if m is not None and m.get_srcSystem() == 1 and match(m):
                return m
        return None

    def command(self, command, *params):
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.link.mav.command_long_send(1, 1, command, 0, *p)
        ack = self.wait("COMMAND_ACK", match=lambda a: a.command == command)
        assert ack is not None
        return ack.result

    def upload(self, items, mission_type=0):
        """Serve the autopilot's requests; return (the MISSION_ACK result, the request message types)."""
        self.link.mav.mission_count_send(1, 1, len(items), mission_type)
        kinds = []
        while True:
            m = self.wait(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"])
            assert m is not None
            if m.get_type() == "MISSION_ACK":
                return m.type, kinds
            kinds.append(m.get_type())
            self.link.mav.mission_item_int_send(*items[m.seq].mission_item_int_args(1, 1))

    def close(self):
        self.link.close()
        self.emu.close()


@pytest.fixture
def ardupilot():
    gcs = GCS("ardupilot-copter")
    yield gcs
    gcs.close()


@pytest.fixture
def px4():
    gcs = GCS("px4")
    yield gcs
    gcs.close()


def items(autopilot, **kw):
    return build_mission(*SURVEY, home=HOME, autopilot=autopilot, int_frames=True, **kw)


def test_ardupilot_arms_only_in_a_mode_that_allows_it(ardupilot):
    assert ardupilot.upload(items("ardupilot-copter"))[0] == mav.MAV_MISSION_ACCEPTED
    assert ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 3) == mav.MAV_RESULT_ACCEPTED  # AUTO, disarmed: allowed
    assert ardupilot.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED
    assert "Arm: Mode not armable" in ardupilot.emu.statustexts
    assert ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 4) == mav.MAV_RESULT_ACCEPTED  # GUIDED
    assert ardupilot.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED


def test_ardupilot_needs_a_3d_fix_to_arm():
    gcs = GCS("ardupilot-copter", gps_fix_type=2)
    try:
        assert gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_FAILED
        assert "PreArm: Need 3D Fix" in gcs.emu.statustexts
    finally:
        gcs.close()


def test_ardupilot_auto_from_the_ground_needs_a_takeoff(ardupilot):
    assert ardupilot.upload(items("ardupilot-copter", takeoff=False))[0] == mav.MAV_MISSION_ACCEPTED
    ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    ardupilot.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ardupilot.command(mav.MAV_CMD_MISSION_START, 1, 3) == mav.MAV_RESULT_DENIED  # no first/last item
    assert ardupilot.command(mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_FAILED
    assert "Auto: Missing Takeoff Cmd" in ardupilot.emu.statustexts and ardupilot.emu.mode == "GUIDED"
    # a PX4-style list (no home at 0) loses its takeoff to seq 0, which ArduPilot keeps for home
    assert ardupilot.upload(items("px4"))[0] == mav.MAV_MISSION_ACCEPTED
    assert ardupilot.command(mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_FAILED
    assert ardupilot.upload(items("ardupilot-copter"))[0] == mav.MAV_MISSION_ACCEPTED
    assert ardupilot.command(mav.MAV_CMD_MISSION_START) == mav.MAV_RESULT_ACCEPTED
    assert ardupilot.emu.wait(lambda e: e.alt > 5.0, 10)


def test_ardupilot_overwrites_item_0_with_its_home_and_requests_plain_items(ardupilot):
    mission = items("ardupilot-copter")
    wrong_home = build_mission(*SURVEY, home=(43.61, 1.46, 0.0), autopilot="ardupilot-copter", int_frames=True)
    result, kinds = ardupilot.upload(wrong_home)
    assert result == mav.MAV_MISSION_ACCEPTED and set(kinds) == {"MISSION_REQUEST"}  # queued_request_send
    ardupilot.command(mav.MAV_CMD_DO_SET_MODE, 1, 4)
    ardupilot.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    home = ardupilot.emu.mission[0]
    assert (round(home.lat, 6), round(home.lon, 6), home.alt) == HOME and len(ardupilot.emu.mission) == len(mission)


def test_ardupilot_rejects_what_it_cannot_store(ardupilot):
    from fieldscout.autopilot import MissionItem

    bad_frame = [*items("ardupilot-copter")[:2],
                 MissionItem(2, mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT, x=1.0, y=1.0, z=-10.0)]
    assert ardupilot.upload(bad_frame)[0] == mav.MAV_MISSION_UNSUPPORTED_FRAME
    bad_cmd = [*items("ardupilot-copter")[:2], MissionItem(2, mav.MAV_FRAME_MISSION, 31000)]
    assert ardupilot.upload(bad_cmd)[0] == mav.MAV_MISSION_UNSUPPORTED
    # an item out of turn is answered INVALID_SEQUENCE and the transfer goes on
    mission = items("ardupilot-copter")
    ardupilot.link.mav.mission_count_send(1, 1, len(mission), 0)
    req = ardupilot.wait("MISSION_REQUEST")
    ardupilot.link.mav.mission_item_int_send(*mission[3].mission_item_int_args(1, 1))
    assert ardupilot.wait("MISSION_ACK").type == mav.MAV_MISSION_INVALID_SEQUENCE
    ardupilot.link.mav.mission_item_int_send(*mission[req.seq].mission_item_int_args(1, 1))
    assert ardupilot.wait("MISSION_REQUEST", match=lambda m: m.seq == 1) is not None


def test_px4_modes_requests_and_items(px4):
    mission = items("px4")
    result, kinds = px4.upload(mission)
    assert result == mav.MAV_MISSION_ACCEPTED and set(kinds) == {"MISSION_REQUEST_INT"}
    assert px4.emu.mission[0].command == mav.MAV_CMD_NAV_TAKEOFF  # no home item
    assert px4.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED  # in AUTO.LOITER
    assert px4.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4) == mav.MAV_RESULT_ACCEPTED
    hb = px4.wait("HEARTBEAT", match=lambda h: h.custom_mode == (4 << 16) | (4 << 24))
    assert hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED and hb.autopilot == 12
    assert px4.emu.wait(lambda e: len(e.photos) == 2, 20)  # IMAGE_START_CAPTURE after each hold
    assert px4.emu.wait(lambda e: e.landed and not e.armed, 30)  # then the return: RTL, land, disarm


def test_a_geofence_breach_sends_the_vehicle_home():
    from fieldscout.autopilot import fence_items

    gcs = GCS("px4")
    try:
        ring = ([43.5999, 43.5999, 43.6001, 43.6001], [1.4499, 1.4501, 1.4501, 1.4499])  # does not hold the survey
        assert gcs.upload(fence_items([ring], int_frames=True), mav.MAV_MISSION_TYPE_FENCE)[0] == 0
        assert gcs.upload(items("px4"))[0] == mav.MAV_MISSION_ACCEPTED
        gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, 4, 4)
        assert gcs.emu.wait(lambda e: e.fence_breaches == 1 and e.mode == "AUTO.RTL", 20)
        assert "Fence Breached" in gcs.emu.statustexts
    finally:
        gcs.close()


def test_the_emulator_checks_its_settings():
    with pytest.raises(InputError, match="ardupilot-copter"):
        Emulator(free_udp_port(), HOME, personality="ardupilot-plane")
