"""A strict MAVLink autopilot emulator: an ArduCopter or PX4 multicopter on a UDP port, flying
faster than real time, with faults that can be injected deterministically.

It lets ``fieldscout fly`` (and the tests) meet the rules a real autopilot enforces without
hardware. It is *not* a flight simulator: the vehicle moves in straight lines at a fixed speed in
a flat local frame around home. What it is strict about is the protocol and the flight rules:

ArduPilot Copter (``personality="ardupilot-copter"``)
    * Mission sequence 0 is home (``AP_MISSION_FIRST_REAL_COMMAND 1``, AP_Mission.h); whatever is
      uploaded there is overwritten with the vehicle's own home when it arms (``set_home``).
    * Arming only in a mode that allows it (``AP_Arming_Copter::arm``: "Mode not armable";
      ``ModeAuto::allows_arming`` is false unless AUTO_OPTIONS says so, so not in AUTO, RTL or
      LAND) and with a 3D GPS fix in position modes ("PreArm: Need 3D Fix").
    * ``MAV_CMD_MISSION_START`` with param1/param2 other than 0 is DENIED ("first-item/last item
      not supported", ``GCS_MAVLINK_Copter::handle_MAV_CMD_MISSION_START``); otherwise it switches
      to AUTO, which ``ModeAuto::init`` refuses when armed on the ground and the mission does not
      start with a takeoff (``AP_Mission::starts_with_takeoff_cmd``): STATUSTEXT "Auto: Missing
      Takeoff Cmd", COMMAND_ACK FAILED, and the vehicle stays in its mode.
    * The upload protocol of ``MissionItemProtocol.cpp``: MISSION_REQUEST (not _INT) for each
      item, re-requested after 1 s, MAV_MISSION_INVALID_SEQUENCE for an item out of turn (the
      transfer goes on), the upload cancelled (MAV_MISSION_OPERATION_CANCELLED) after 8 s of
      silence, and an item that ``AP_Mission`` cannot store ends it with its error
      (MAV_MISSION_UNSUPPORTED for an unknown command, MAV_MISSION_UNSUPPORTED_FRAME for a
      position in a non-global frame, MAV_MISSION_INVALID_PARAM5_X/6_Y for a position off the globe).
    * MISSION_ITEM_REACHED when a command completes (``ModeAuto::verify_command_callback``): for a
      waypoint at the *end* of its hold (NAV_WAYPOINT param1, whole seconds), and for each DO
      command as it runs.
    * A takeoff item is skipped when already above its altitude; RTL climbs to RTL_ALT (15 m),
      flies to the nearest of home and the rally points, lands and disarms. Modes are the
      ``custom_mode`` numbers of ``Copter::Mode::Number`` (STABILIZE 0, AUTO 3, GUIDED 4, LOITER 5,
      RTL 6, LAND 9), set with MAV_CMD_DO_SET_MODE (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
      param2 the mode).

PX4 multicopter (``personality="px4"``)
    * Mission sequence 0 is the first real item (no home item).
    * ``custom_mode`` packs main and sub mode (``px4_custom_mode.h``: main mode in bits 16-23, sub
      mode in bits 24-31); AUTO.LOITER (4, 3), AUTO.MISSION (4, 4), AUTO.RTL (4, 5), AUTO.LAND
      (4, 6), POSCTL (3, 0), set with MAV_CMD_DO_SET_MODE (param2 main, param3 sub).
    * Arming is refused with TEMPORARILY_REJECTED in RTL or LAND or without a 3D fix.
    * Mission mode from the ground: "If the mission does not have a TAKEOFF command then PX4 will
      fly the vehicle to the minimum altitude before executing the remainder" (PX4 user guide,
      Mission mode); with ``px4_takeoff_required=True`` (as with ``MIS_TKO_LAND_REQ`` set to
      require a takeoff) such a mission is refused instead.
    * A takeoff item met in the air is flown as a waypoint to its own position (back over home).
    * MISSION_REQUEST_INT for each item; a RTL item switches to AUTO.RTL.

Both: geofence (``MAV_MISSION_TYPE_FENCE`` polygons; a breach in flight switches to RTL) and rally
points (``MAV_MISSION_TYPE_RALLY``) uploaded with their own mission type; HOME_POSITION on
MAV_CMD_REQUEST_MESSAGE once the GPS has a fix; HEARTBEAT (armed flag, custom mode,
system status), GLOBAL_POSITION_INT, GPS_RAW_INT, SYS_STATUS and BATTERY_STATUS (a battery that
drains while armed), MISSION_CURRENT (with ``total``), EXTENDED_SYS_STATE and STATUSTEXT; a GCS
failsafe (RTL) when the ground station's heartbeat stops for ``gcs_failsafe_s`` (wall clock).

Time: the emulator advances ``time_scale`` vehicle seconds per wall second, in steps of
``time_scale / rate_hz``; vehicle time is what ``time_boot_ms`` reports. The link itself runs in
wall time (the GCS failsafe, the upload re-requests). Faults (:class:`Faults`) are keyed on
message counts or drawn from a seeded generator, so a test is repeatable.
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from ..errors import InputError
from .link import mavlink2_connection

__all__ = ["Emulator", "Faults", "free_udp_port"]

log = logging.getLogger(__name__)

_UPLOAD_TIMEOUT_S = 8.0  # MissionItemProtocol::upload_timeout_ms
_REQUEST_RESEND_S = 1.0  # MissionItemProtocol::update: wp_recv_timeout_ms

_AP_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
             "POSHOLD": 16, "BRAKE": 17}
_AP_ARMABLE = {"STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "POSHOLD"}
_AP_NEEDS_GPS = {"AUTO", "GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE"}
_PX4_MODES = {"MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "AUTO.TAKEOFF": (4, 2), "AUTO.LOITER": (4, 3),
              "AUTO.MISSION": (4, 4), "AUTO.RTL": (4, 5), "AUTO.LAND": (4, 6)}
_PX4_ARMABLE = {"MANUAL", "ALTCTL", "POSCTL", "AUTO.LOITER", "AUTO.MISSION", "AUTO.TAKEOFF"}

_GLOBAL_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_RELATIVE_ALT, mav.MAV_FRAME_GLOBAL_INT,
                  mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mav.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                  mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT}
_ABSOLUTE_FRAMES = {mav.MAV_FRAME_GLOBAL, mav.MAV_FRAME_GLOBAL_INT}
_POSITIONAL = {mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND,
               mav.MAV_CMD_NAV_LOITER_TIME, mav.MAV_CMD_NAV_LOITER_UNLIM}
_NAV = _POSITIONAL | {mav.MAV_CMD_NAV_RETURN_TO_LAUNCH}
_DO = {mav.MAV_CMD_DO_DIGICAM_CONTROL, mav.MAV_CMD_IMAGE_START_CAPTURE, mav.MAV_CMD_DO_CHANGE_SPEED,
       mav.MAV_CMD_DO_SET_CAM_TRIGG_DIST, mav.MAV_CMD_DO_SET_ROI_NONE}
_FENCE_CMDS = {mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION}
_WGS84_A = 6378137.0
_WGS84_E2 = 6.69437999014e-3


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Faults:
    """Faults to inject. Counts are 1-based and deterministic; probabilities use ``seed``.

    Attributes
    ----------
    seed : int
        Seeds the generator of ``loss``, ``duplicate`` and ``reorder``.
    loss, duplicate, reorder : float
        Probability that an outgoing message is dropped, sent twice, or held back and sent after
        the next 1-5 messages.
    loss_in : float
        Probability that an incoming message (from the ground station) is dropped.
    drop_first_count : bool
        Ignore the first MISSION_COUNT (the ground station must resend it).
    foreign_system : bool
        Once the first upload starts, a second system (id 2) on the same link reports its own
        HEARTBEAT, positions 6.7 km away, MISSION_CURRENT and MISSION_ITEM_REACHED.
    foreign_from_start : bool
        The second system talks from the start (two autopilots on one link).
    zero_fix_at : tuple of int
        GLOBAL_POSITION_INT messages (by count) sent as latitude 0, longitude 0.
    glitch_at : tuple of int
        GLOBAL_POSITION_INT messages (by count) from which ``glitch_len`` fixes jump ``glitch_m``
        north (a GPS glitch).
    delay_reached_s : float
        Every MISSION_ITEM_REACHED is sent this much vehicle time late.
    duplicate_reached_s : float or None
        Every MISSION_ITEM_REACHED is sent again this much vehicle time later.
    lose_reached : tuple of int
        MISSION_ITEM_REACHED of survey waypoints (NAV_WAYPOINT items, by count) never sent.
    deny_rtl : int
        Deny this many RTL requests (MAV_CMD_NAV_RETURN_TO_LAUNCH or a mode change to RTL), -1 all.
    reject_upload : dict of int to int
        Completed mission uploads (by count) answered with this MAV_MISSION_RESULT instead of
        ACCEPTED (and discarded).
    silent_after_reached : int or None
        After this many MISSION_ITEM_REACHED the link goes silent both ways ...
    silent_for_s : float or None
        ... for this many wall seconds (None: for good).
    """

    seed: int = 0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    loss_in: float = 0.0
    drop_first_count: bool = False
    foreign_system: bool = False
    foreign_from_start: bool = False
    zero_fix_at: tuple[int, ...] = ()
    glitch_at: tuple[int, ...] = ()
    glitch_len: int = 5
    glitch_m: float = 500.0
    delay_reached_s: float = 0.0
    duplicate_reached_s: float | None = None
    lose_reached: tuple[int, ...] = ()
    deny_rtl: int = 0
    reject_upload: dict[int, int] = field(default_factory=dict)
    silent_after_reached: int | None = None
    silent_for_s: float | None = None


@dataclass
class _Item:
    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat: float
    lon: float
    alt: float
    autocontinue: int = 1


@dataclass
class _Upload:
    mission_type: int
    count: int
    src: tuple[int, int]
    items: list[_Item | None]
    expect: int = 0
    last_rx: float = 0.0
    last_request: float = 0.0


class Emulator(threading.Thread):
    """An emulated multicopter autopilot that talks MAVLink 2 over UDP.

    Parameters
    ----------
    port : int
        UDP port on 127.0.0.1 that the ground station listens on (``udpin:127.0.0.1:PORT``, or
        ``udp:127.0.0.1:PORT`` in pymavlink's spelling); the emulator sends there and answers
        whatever comes back.
    home : (float, float, float)
        Latitude, longitude (degrees) and ground altitude above mean sea level (m) where the
        vehicle stands at power-on.
    personality : {"ardupilot-copter", "px4"}
    time_scale : float
        Vehicle seconds per wall second (1 = real time).
    rate_hz : float
        Emulation steps per wall second (each step sends a GLOBAL_POSITION_INT).
    speed_m_s, climb_m_s : float
        Horizontal and vertical speed.
    gps_fix_type : int
        GPS_RAW_INT fix type (3 = 3D); the vehicle refuses to arm below 3.
    battery_pct, battery_drain_pct_per_min : float
        Battery at power-on and its drain while armed (vehicle time).
    px4_takeoff_required : bool
        PX4 only: refuse a mission without a takeoff from the ground (``MIS_TKO_LAND_REQ``).
    gcs_failsafe_s : float or None
        Wall seconds without a ground-station HEARTBEAT after which a flying vehicle returns (RTL).
    faults : Faults, optional
    system_id, component_id : int
    max_items : int, optional
        Most items of one mission type the vehicle stores; a longer upload gets
        MAV_MISSION_NO_SPACE. Default: 700 for ArduPilot (a board without SD-card mission
        storage holds about that many), 2000 for PX4 (``NUM_MISSIONS_SUPPORTED`` on NuttX boards).

    Attributes
    ----------
    mission, fence, rally : list
        The stored items of each mission type (after the autopilot's own changes: ArduPilot's
        item 0 is its home once armed).
    uploads : dict of int to int
        Completed uploads per MAV_MISSION_TYPE.
    photos : list of (float, float, int)
        Where each camera item fired: latitude, longitude, mission sequence.
    reached : list of (int, float, float, float)
        Each completed mission item: sequence, latitude, longitude, vehicle time (s).
    track : list of (float, float, float)
        The true position at every step: vehicle time (s), latitude, longitude.
    rtl_requests, rtl_denied : int
    statustexts : list of str
    mode, armed, landed
        The flight state now.
    """

    def __init__(self, port: int, home: tuple[float, float, float], *, personality: str = "ardupilot-copter",
                 time_scale: float = 1.0, rate_hz: float = 50.0, speed_m_s: float = 8.0, climb_m_s: float = 3.0,
                 gps_fix_type: int = 3, battery_pct: float = 100.0, battery_drain_pct_per_min: float = 3.0,
                 px4_takeoff_required: bool = False, gcs_failsafe_s: float | None = 5.0,
                 faults: Faults | None = None, system_id: int = 1, component_id: int = 1,
                 max_items: int | None = None):
        super().__init__(daemon=True, name=f"fieldscout-emulator-{port}")
        if personality not in ("ardupilot-copter", "px4"):
            raise InputError(f"the emulator flies 'ardupilot-copter' or 'px4', not {personality!r}")
        if not (len(home) == 3 and abs(home[0]) <= 90 and abs(home[1]) <= 180):
            raise InputError(f"emulator home must be (lat, lon, altitude AMSL), got {home!r}")
        if not (time_scale > 0 and rate_hz > 0):
            raise InputError("time_scale and rate_hz must be positive")
        self.port = int(port)
        self.personality = personality
        self.px4 = personality == "px4"
        self.origin = (float(home[0]), float(home[1]))
        self.home_amsl = float(home[2])
        self.time_scale = float(time_scale)
        self.rate_hz = float(rate_hz)
        self.dt = self.time_scale / self.rate_hz
        self.speed = float(speed_m_s)
        self.climb = float(climb_m_s)
        self.gps_fix_type = int(gps_fix_type)
        self.battery = float(battery_pct)
        self.drain = float(battery_drain_pct_per_min) / 60.0
        self.px4_takeoff_required = bool(px4_takeoff_required)
        self.gcs_failsafe_s = gcs_failsafe_s
        self.faults = faults or Faults()
        self.sysid, self.compid = int(system_id), int(component_id)
        self.max_items = int(max_items) if max_items is not None else (2000 if personality == "px4" else 700)
        self.rtl_alt = 30.0 if self.px4 else 15.0
        lat0 = math.radians(self.origin[0])
        # metres per degree at home (WGS84 radii of curvature): exact enough over a field
        rn = _WGS84_A / math.sqrt(1 - _WGS84_E2 * math.sin(lat0) ** 2)
        rm = rn * (1 - _WGS84_E2) / (1 - _WGS84_E2 * math.sin(lat0) ** 2)
        self._m_per_deg = (math.radians(1) * rm, math.radians(1) * rn * math.cos(lat0))

        self.conn = mavlink2_connection(f"udpout:127.0.0.1:{self.port}", source_system=self.sysid,
                                        source_component=self.compid)
        self._foreign = None
        self._rng = np.random.default_rng(self.faults.seed)
        self._halt = threading.Event()
        self.error: BaseException | None = None
        self._lock = threading.Lock()

        # flight state (north, east metres from the power-on position; altitude above home)
        self.n = self.e = 0.0
        self.alt = 0.0
        self.armed = False
        self.landed = True
        self.mode = "AUTO.LOITER" if self.px4 else "STABILIZE"
        self.home: tuple[float, float] | None = None  # (north, east); set with the first 3D fix
        self.t = 0.0  # vehicle seconds since boot
        self.mission: list[_Item] = []
        self.fence: list[_Item] = []
        self.rally: list[_Item] = []
        self.cur = 0
        self.mission_running = False
        self._hold_until: float | None = None
        self._rtl: dict[str, Any] | None = None  # active return: target, phase
        self._land_target: tuple[float, float] | None = None
        self._min_alt_climb = False  # PX4: climbing to the minimum altitude before a takeoff-less mission
        self._guided_target: tuple[float, float, float] | None = None
        self._rx: dict[int, _Upload] = {}
        self._pending: list[tuple[float, Any]] = []  # (vehicle time, message) sent later
        self._held: deque = deque()  # (release after n messages, message) for reordering
        self._sent = 0
        self._positions = 0
        self._glitch_left = 0
        self._waypoints_reached = 0
        self._reached_total = 0
        self._silent_since: float | None = None
        self._last_gcs_hb = time.monotonic()
        self._gcs_seen = False
        self._counts_seen = 0
        self._completed_mission_uploads = 0
        self._next_hb = self._next_slow = 0.0
        self._last_current_sent: int | None = None

        self.uploads: dict[int, int] = {0: 0, 1: 0, 2: 0}
        self.photos: list[tuple[float, float, int]] = []
        self.reached: list[tuple[int, float, float, float]] = []
        self.track: list[tuple[float, float, float]] = []
        self.statustexts: list[str] = []
        self.commands: list[tuple[int, int]] = []  # (MAV_CMD, MAV_RESULT) as answered
        self.rtl_requests = 0
        self.rtl_denied = 0
        self._last_rtl_denied = False
        self.fence_breaches = 0
        self.mission_log: list[list[_Item]] = []
        self._pilot: deque = deque()

    # ------------------------------------------------------------------ public
    @property
    def lat_lon(self) -> tuple[float, float]:
        """The true position now."""
        return self._to_latlon(self.n, self.e)

    def position_at(self, t_s: float) -> tuple[float, float]:
        """The true position at vehicle time ``t_s`` (the last step at or before it)."""
        with self._lock:
            track = list(self.track)
        times = [row[0] for row in track]
        i = max(0, int(np.searchsorted(times, t_s, side="right")) - 1)
        return track[i][1], track[i][2]

    def wait(self, predicate: Callable[[Emulator], bool], timeout_s: float = 30.0) -> bool:
        """Wait (wall clock) until ``predicate(self)`` holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.01)
        return predicate(self)

    def pilot(self, action: str, mode: str | None = None) -> None:
        """Act as the pilot on the RC: ``"arm"`` (with the same checks as a MAVLink arming) or
        ``"mode"`` with a mode name (``"LOITER"``, ``"POSCTL"``...); done at the next step."""
        self._pilot.append((action, mode))

    def close(self) -> None:
        """Stop the emulator thread and its sockets."""
        self._halt.set()
        if self.is_alive():
            self.join(timeout=5)
        self.conn.close()
        if self._foreign is not None:
            self._foreign.close()

    def __enter__(self) -> Emulator:
        if not self.is_alive():
            self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def run(self) -> None:
        next_step = time.monotonic()
        try:
            while not self._halt.is_set():
                self._step()
                next_step += 1.0 / self.rate_hz
                pause = next_step - time.monotonic()
                if pause > 0:
                    time.sleep(pause)
                else:
                    next_step = time.monotonic()  # fell behind (a busy machine): do not race to catch up
        except BaseException as exc:  # pragma: no cover - surfaced to the test through .error
            self.error = exc
            log.exception("emulator stopped")

    # -------------------------------------------------------------- geometry
    def _to_latlon(self, n: float, e: float) -> tuple[float, float]:
        return self.origin[0] + n / self._m_per_deg[0], self.origin[1] + e / self._m_per_deg[1]

    def _to_ne(self, lat: float, lon: float) -> tuple[float, float]:
        return (lat - self.origin[0]) * self._m_per_deg[0], (lon - self.origin[1]) * self._m_per_deg[1]

    def _item_alt(self, it: _Item) -> float:
        """Altitude above home of a positional item (absolute frames are AMSL)."""
        return it.alt - self.home_amsl if it.frame in _ABSOLUTE_FRAMES else it.alt

    # ------------------------------------------------------------------ the link
    @property
    def _silent(self) -> bool:
        if self._silent_since is None:
            return False
        span = self.faults.silent_for_s
        if span is not None and time.monotonic() - self._silent_since >= span:
            self._silent_since = None
            self.faults.silent_after_reached = None
            return False
        return True

    def _send(self, msg: Any, *, faults: bool = True) -> None:
        if self._silent:
            return
        f = self.faults
        if faults:
            if f.loss and self._rng.random() < f.loss:
                return
            if f.reorder and self._rng.random() < f.reorder:
                self._held.append([int(self._rng.integers(1, 6)), msg])
                return
        self.conn.mav.send(msg)
        self._sent += 1
        if faults and f.duplicate and self._rng.random() < f.duplicate:
            self.conn.mav.send(msg)
        for entry in list(self._held):
            entry[0] -= 1
            if entry[0] <= 0:
                self._held.remove(entry)
                self.conn.mav.send(entry[1])

    def _text(self, text: str, severity: int = mav.MAV_SEVERITY_WARNING) -> None:
        self.statustexts.append(text)
        self._send(self.conn.mav.statustext_encode(severity, text.encode()[:50]), faults=False)

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self.commands.append((command, result))
        self._send(self.conn.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    # --------------------------------------------------------------- the step
    def _step(self) -> None:
        self.t += self.dt
        while self._pilot:
            action, mode = self._pilot.popleft()
            if action == "arm":
                self._arm_disarm((1.0, 0.0))
            elif action == "mode" and mode is not None:
                self._set_mode(mode)
        self._receive()
        f = self.faults
        if self._foreign is None and (f.foreign_from_start or (f.foreign_system and self._counts_seen)):
            self._foreign = mavlink2_connection(f"udpout:127.0.0.1:{self.port}", source_system=2,
                                                source_component=1)
        self._uploads_tick()
        self._failsafes()
        self._fly()
        with self._lock:
            self.track.append((self.t, *self.lat_lon))
        self._telemetry()
        due = [m for t, m in self._pending if t <= self.t]
        self._pending = [(t, m) for t, m in self._pending if t > self.t]
        for m in due:
            self._send(m, faults=False)

    def _receive(self) -> None:
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is None:
                return
            if self._silent or msg.get_type() == "BAD_DATA":
                continue
            if self.faults.loss_in and self._rng.random() < self.faults.loss_in:
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                if msg.type == mav.MAV_TYPE_GCS:
                    self._last_gcs_hb = time.monotonic()
                    self._gcs_seen = True
                continue
            target = getattr(msg, "target_system", None)
            if target not in (None, 0, self.sysid):
                continue  # mavlink_check_target: for another system
            handler = getattr(self, f"_on_{kind.lower()}", None)
            if handler is not None:
                handler(msg, src)

    # ----------------------------------------------------------- upload protocol
    def _request(self, up: _Upload) -> None:
        up.last_request = time.monotonic()
        if self.px4:
            m = self.conn.mav.mission_request_int_encode(up.src[0], up.src[1], up.expect, up.mission_type)
        else:  # MissionItemProtocol::queued_request_send sends MISSION_REQUEST
            m = self.conn.mav.mission_request_encode(up.src[0], up.src[1], up.expect, up.mission_type)
        self._send(m)

    def _mission_ack(self, src: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(self.conn.mav.mission_ack_encode(src[0], src[1], result, mission_type))

    def _on_mission_count(self, msg: Any, src: tuple[int, int]) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype == mav.MAV_MISSION_TYPE_MISSION:
            self._counts_seen += 1
            if self.faults.drop_first_count and self._counts_seen == 1:
                return
        if mtype not in (0, 1, 2):
            self._mission_ack(src, mav.MAV_MISSION_UNSUPPORTED, mtype)
            return
        busy = self._rx.get(mtype)
        if busy is not None and busy.src != src:
            self._mission_ack(src, mav.MAV_MISSION_DENIED, mtype)  # someone else is uploading
            return
        if msg.count > self.max_items:
            self._text(f"Only {self.max_items} items are supported")
            self._mission_ack(src, mav.MAV_MISSION_NO_SPACE, mtype)
            return
        if msg.count == 0:
            self._store(mtype, [], src)
            return
        now = time.monotonic()
        self._rx[mtype] = up = _Upload(mtype, int(msg.count), src, [None] * int(msg.count), 0, now, now)
        self._request(up)

    def _on_mission_item_int(self, msg: Any, src: tuple[int, int]) -> None:
        self._item(msg, src, scaled=True)

    def _on_mission_item(self, msg: Any, src: tuple[int, int]) -> None:
        self._item(msg, src, scaled=False)

    def _item(self, msg: Any, src: tuple[int, int], scaled: bool) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        up = self._rx.get(mtype)
        if up is None:
            return  # not receiving: an item late or twice after the end
        if msg.seq != up.expect:
            self._mission_ack(src, mav.MAV_MISSION_INVALID_SEQUENCE, mtype)  # the transfer goes on
            return
        if src != up.src:
            self._mission_ack(src, mav.MAV_MISSION_DENIED, mtype)
            return
        is_global = msg.frame in _GLOBAL_FRAMES
        lat = msg.x / 1e7 if (scaled and is_global) else float(msg.x)
        lon = msg.y / 1e7 if (scaled and is_global) else float(msg.y)
        result = self._check_item(mtype, msg, lat, lon)
        if result != mav.MAV_MISSION_ACCEPTED:
            del self._rx[mtype]
            self._mission_ack(src, result, mtype)
            return
        up.items[msg.seq] = _Item(msg.seq, msg.frame, msg.command, (msg.param1, msg.param2, msg.param3, msg.param4),
                                  lat, lon, float(msg.z), int(msg.autocontinue))
        up.expect += 1
        up.last_rx = time.monotonic()
        if up.expect < up.count:
            self._request(up)
            return
        del self._rx[mtype]
        self._store(mtype, [it for it in up.items if it is not None], src)

    def _check_item(self, mtype: int, msg: Any, lat: float, lon: float) -> int:
        """What ``AP_Mission::mavlink_int_to_mission_cmd`` / PX4's mission feasibility would say."""
        cmd, frame = msg.command, msg.frame
        if mtype == mav.MAV_MISSION_TYPE_MISSION:
            if cmd not in _NAV and cmd not in _DO:
                return mav.MAV_MISSION_UNSUPPORTED
            if cmd == mav.MAV_CMD_IMAGE_START_CAPTURE and not self.px4 and msg.param3 != 1:
                return mav.MAV_MISSION_INVALID_PARAM3
            if cmd in _POSITIONAL and frame not in _GLOBAL_FRAMES:
                return mav.MAV_MISSION_UNSUPPORTED_FRAME
            if cmd in _POSITIONAL:
                if not -90 <= lat <= 90:
                    return mav.MAV_MISSION_INVALID_PARAM5_X
                if not -180 <= lon <= 180:
                    return mav.MAV_MISSION_INVALID_PARAM6_Y
            return mav.MAV_MISSION_ACCEPTED
        if mtype == mav.MAV_MISSION_TYPE_FENCE:
            if cmd not in _FENCE_CMDS:
                return mav.MAV_MISSION_UNSUPPORTED
            if frame not in _GLOBAL_FRAMES:
                return mav.MAV_MISSION_UNSUPPORTED_FRAME
            if msg.param1 < 3:
                return mav.MAV_MISSION_INVALID_PARAM1
        elif mtype == mav.MAV_MISSION_TYPE_RALLY:
            if cmd != mav.MAV_CMD_NAV_RALLY_POINT:
                return mav.MAV_MISSION_UNSUPPORTED
            if frame not in _GLOBAL_FRAMES:
                return mav.MAV_MISSION_UNSUPPORTED_FRAME
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            return mav.MAV_MISSION_INVALID_PARAM5_X
        return mav.MAV_MISSION_ACCEPTED

    def _store(self, mtype: int, items: list[_Item], src: tuple[int, int]) -> None:
        if mtype == mav.MAV_MISSION_TYPE_FENCE:
            i, ok = 0, True
            while i < len(items):  # each polygon's vertices carry its vertex count in param1
                k = int(items[i].params[0])
                group = items[i:i + k]
                ok &= len(group) == k and all(int(it.params[0]) == k and it.command == items[i].command
                                              for it in group)
                i += max(k, 1)
            if not ok:
                self._mission_ack(src, mav.MAV_MISSION_INVALID_PARAM1, mtype)
                return
            self.fence = items
        elif mtype == mav.MAV_MISSION_TYPE_RALLY:
            self.rally = items
        else:
            self._completed_mission_uploads += 1
            reject = self.faults.reject_upload.get(self._completed_mission_uploads)
            if reject is not None:
                self._mission_ack(src, int(reject), mtype)
                return
            if not self.px4 and items and self.home is not None and self.armed:
                items[0] = self._home_item()  # ArduPilot keeps its own home at seq 0
            self.mission = items
            self.mission_log.append(list(items))
            if self.mission_running:
                # the command index carries over; the current command restarts from the new list
                self.cur = min(self.cur, max(len(items) - 1, 0))
                self._hold_until = None
                if not items:
                    self.mission_running = False
            else:
                self.cur = 1 if (not self.px4 and len(items) > 1) else 0
        self.uploads[mtype] += 1
        self._mission_ack(src, mav.MAV_MISSION_ACCEPTED, mtype)
        if mtype == mav.MAV_MISSION_TYPE_MISSION:
            self._send_current()

    def _home_item(self) -> _Item:
        assert self.home is not None
        lat, lon = self._to_latlon(*self.home)
        return _Item(0, mav.MAV_FRAME_GLOBAL, mav.MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), lat, lon, self.home_amsl)

    def _uploads_tick(self) -> None:
        now = time.monotonic()
        for mtype, up in list(self._rx.items()):
            if now - up.last_rx > _UPLOAD_TIMEOUT_S:
                del self._rx[mtype]
                self._mission_ack(up.src, mav.MAV_MISSION_OPERATION_CANCELLED, mtype)
            elif now - up.last_request > _REQUEST_RESEND_S:
                self._request(up)

    def _on_mission_set_current(self, msg: Any, src: tuple[int, int]) -> None:
        if 0 <= msg.seq < len(self.mission):
            self.cur = max(int(msg.seq), 0 if self.px4 else 1)
            self._hold_until = None
            self._land_target = None
            if self.mission_running and self._rtl is not None and self.mode == "AUTO":
                self._rtl = None  # ArduPilot: leaving the RTL item for another one
        self._send_current()

    def _on_mission_request_list(self, msg: Any, src: tuple[int, int]) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        items = {0: self.mission, 1: self.fence, 2: self.rally}.get(mtype, [])
        self._send(self.conn.mav.mission_count_encode(src[0], src[1], len(items), mtype))

    def _on_mission_clear_all(self, msg: Any, src: tuple[int, int]) -> None:
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype == 0:
            self.mission, self.mission_running = [], False
        elif mtype == 1:
            self.fence = []
        elif mtype == 2:
            self.rally = []
        self._mission_ack(src, mav.MAV_MISSION_ACCEPTED, mtype)

    # --------------------------------------------------------------- commands
    def _on_command_long(self, msg: Any, src: tuple[int, int]) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._ack(msg.command, self._command(msg.command, p), src)

    def _on_command_int(self, msg: Any, src: tuple[int, int]) -> None:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x / 1e7, msg.y / 1e7, msg.z)
        self._ack(msg.command, self._command(msg.command, p), src)

    def _command(self, cmd: int, p: Sequence[float]) -> int:
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm_disarm(p)
        if cmd == mav.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mav.MAV_RESULT_UNSUPPORTED
            name = self._mode_name(p)
            if name is None:
                return mav.MAV_RESULT_UNSUPPORTED
            return mav.MAV_RESULT_ACCEPTED if self._set_mode(name) else mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_MISSION_START:
            if not self.px4 and (p[0] != 0 or p[1] != 0):
                return mav.MAV_RESULT_DENIED  # first-item/last-item not supported
            return mav.MAV_RESULT_ACCEPTED if self._set_mode("AUTO.MISSION" if self.px4 else "AUTO") \
                else mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return mav.MAV_RESULT_ACCEPTED if self._set_mode("AUTO.RTL" if self.px4 else "RTL") \
                else (mav.MAV_RESULT_DENIED if self._denied_rtl else mav.MAV_RESULT_FAILED)
        if cmd == mav.MAV_CMD_NAV_LAND:
            return mav.MAV_RESULT_ACCEPTED if self._set_mode("AUTO.LAND" if self.px4 else "LAND") \
                else mav.MAV_RESULT_FAILED
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            return self._guided_takeoff(p[6])
        if cmd == mav.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]))
        if cmd in (mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            return mav.MAV_RESULT_ACCEPTED
        if cmd == mav.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(p[0])
            if not 0 <= seq < len(self.mission):
                return mav.MAV_RESULT_DENIED
            self.cur, self._hold_until = seq, None
            self._send_current()
            return mav.MAV_RESULT_ACCEPTED
        return mav.MAV_RESULT_UNSUPPORTED

    def _mode_name(self, p: Sequence[float]) -> str | None:
        if self.px4:
            want = (int(p[1]), int(p[2]))
            return next((k for k, v in _PX4_MODES.items() if v == want), None)
        return next((k for k, v in _AP_MODES.items() if v == int(p[1])), None)

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode of the mode now."""
        if self.px4:
            main, sub = _PX4_MODES[self.mode]
            return (main << 16) | (sub << 24)
        return _AP_MODES[self.mode]

    @property
    def _denied_rtl(self) -> bool:
        return self.rtl_denied > 0 and self._last_rtl_denied

    def _set_mode(self, name: str) -> bool:
        """Enter a mode, with the checks of its ``init`` (False: refused, the mode stays)."""
        self._last_rtl_denied = False
        if name in ("RTL", "AUTO.RTL"):
            self.rtl_requests += 1
            deny = self.faults.deny_rtl
            if deny == -1 or self.rtl_denied < deny:
                self.rtl_denied += 1
                self._last_rtl_denied = True
                self._text("RTL refused" if not self.px4 else "Return mode refused")
                return False
        needs_gps = name in _AP_NEEDS_GPS or name.startswith("AUTO.")
        if needs_gps and self.gps_fix_type < 3:
            self._text("Flight mode change failed: need position estimate")
            return False
        if name in ("AUTO", "AUTO.MISSION"):
            if not self._auto_init():
                return False
        if name in ("RTL", "AUTO.RTL"):
            if self.landed and not self.armed:
                return False  # nothing to return: on the ground, disarmed
            self._start_rtl()
        elif name in ("LAND", "AUTO.LAND"):
            self._rtl = None
            self._land_target = (self.n, self.e)
        else:
            self._rtl = None
            self._land_target = None
        if name in ("GUIDED", "LOITER", "AUTO.LOITER", "POSCTL", "ALT_HOLD", "STABILIZE", "POSHOLD", "BRAKE"):
            self.mission_running = False
            self._guided_target = None
        self.mode = name
        return True

    def _auto_init(self) -> bool:
        usable = self.mission[1:] if not self.px4 else self.mission
        if not usable:
            self._text("Mission rejected: no mission items" if self.px4 else "Auto: mission empty")
            return False
        first_nav = next((it for it in usable if it.command in _NAV), None)
        starts_with_takeoff = first_nav is not None and first_nav.command == mav.MAV_CMD_NAV_TAKEOFF
        on_ground_armed = self.armed and self.landed
        if not self.px4 and on_ground_armed and not starts_with_takeoff:
            self._text("Auto: Missing Takeoff Cmd", mav.MAV_SEVERITY_CRITICAL)  # ModeAuto::init
            return False
        if self.px4 and self.landed and not starts_with_takeoff and self.px4_takeoff_required:
            self._text("Mission rejected: takeoff item required", mav.MAV_SEVERITY_CRITICAL)
            return False
        if not self.mission_running:
            self.mission_running = True
            self._hold_until = None
            if not self.px4:
                self.cur = max(self.cur, 1)
            if self.px4 and self.landed and not starts_with_takeoff and self.armed:
                self._min_alt_climb = True  # PX4 climbs to the minimum altitude first
        self._rtl = None
        self._send_current()
        return True

    def _arm_disarm(self, p: Sequence[float]) -> int:
        refused = mav.MAV_RESULT_TEMPORARILY_REJECTED if self.px4 else mav.MAV_RESULT_FAILED
        if p[0] == 1:
            if self.armed:
                return mav.MAV_RESULT_ACCEPTED
            armable = _PX4_ARMABLE if self.px4 else _AP_ARMABLE
            if self.mode not in armable:
                self._text("Arming denied: flight mode not armable" if self.px4 else "Arm: Mode not armable")
                return refused
            if self.gps_fix_type < 3:
                self._text("Arming denied: no 3D fix" if self.px4 else "PreArm: Need 3D Fix")
                return refused
            if self.battery < 10:
                self._text("Arming denied: low battery" if self.px4 else "PreArm: Battery below minimum")
                return refused
            self.armed = True
            self.home = (self.n, self.e)  # home is where the vehicle arms
            if not self.px4 and self.mission:
                self.mission[0] = self._home_item()
            self._text("Arming motors" if not self.px4 else "Armed by external command", mav.MAV_SEVERITY_INFO)
            self._send_home()
            return mav.MAV_RESULT_ACCEPTED
        if p[0] == 0:
            if self.landed or p[1] == 21196:
                self._disarm()
                return mav.MAV_RESULT_ACCEPTED
            return refused
        return mav.MAV_RESULT_DENIED

    def _disarm(self) -> None:
        self.armed = False
        self.mission_running = False
        self._rtl = None
        self._land_target = None
        self._hold_until = None

    def _guided_takeoff(self, alt: float) -> int:
        if self.px4:
            return mav.MAV_RESULT_UNSUPPORTED
        if not (self.mode == "GUIDED" and self.armed and self.landed and alt > 0):
            return mav.MAV_RESULT_FAILED
        self._guided_target = (self.n, self.e, float(alt))
        return mav.MAV_RESULT_ACCEPTED

    def _request_message(self, msg_id: int) -> int:
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            if self.home is None:
                return mav.MAV_RESULT_FAILED
            self._send_home()
            return mav.MAV_RESULT_ACCEPTED
        if msg_id in (mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mav.MAVLINK_MSG_ID_SYS_STATUS,
                      mav.MAVLINK_MSG_ID_MISSION_CURRENT, mav.MAVLINK_MSG_ID_GPS_RAW_INT):
            return mav.MAV_RESULT_ACCEPTED  # sent anyway with the next telemetry
        return mav.MAV_RESULT_UNSUPPORTED

    # ----------------------------------------------------------------- flying
    def _failsafes(self) -> None:
        if self.gps_fix_type >= 3 and self.home is None:
            self.home = (self.n, self.e)  # ArduPilot and PX4 set home with the first good fix
        if self.armed:
            self.battery = max(0.0, self.battery - self.drain * self.dt)
        flying = self.armed and not self.landed
        if not flying:
            return
        if (self.gcs_failsafe_s is not None and self._gcs_seen and not self._returning
                and time.monotonic() - self._last_gcs_hb > self.gcs_failsafe_s):
            self._text("GCS Failsafe", mav.MAV_SEVERITY_CRITICAL)
            self._force_rtl()
        if self.fence and not self._returning and not self._inside_fence(*self.lat_lon):
            self.fence_breaches += 1
            self._text("Fence Breached", mav.MAV_SEVERITY_CRITICAL)
            self._force_rtl()

    @property
    def _returning(self) -> bool:
        return self._rtl is not None or self._land_target is not None

    def _force_rtl(self) -> None:
        self.mode = "AUTO.RTL" if self.px4 else "RTL"
        self.mission_running = False
        self._start_rtl()

    def _inside_fence(self, lat: float, lon: float) -> bool:
        inside_any, groups, i = False, 0, 0
        while i < len(self.fence):
            k = max(int(self.fence[i].params[0]), 1)
            group = self.fence[i:i + k]
            ring = [(it.lat, it.lon) for it in group]
            hit = _point_in_ring(lat, lon, ring)
            if group[0].command == mav.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION:
                if hit:
                    return False
            else:
                groups += 1
                inside_any |= hit
            i += k
        return inside_any or groups == 0

    def _start_rtl(self) -> None:
        home = self.home if self.home is not None else (0.0, 0.0)
        targets = [home] + [self._to_ne(it.lat, it.lon) for it in self.rally]
        target = min(targets, key=lambda t: math.hypot(t[0] - self.n, t[1] - self.e))
        self._rtl = {"target": target, "phase": "climb"}
        self._hold_until = None
        self._guided_target = None

    def _move(self, n: float, e: float, alt: float) -> bool:
        """One step toward (n, e, alt); True once there."""
        dn, de = n - self.n, e - self.e
        d = math.hypot(dn, de)
        step = self.speed * self.dt
        if d <= step:
            self.n, self.e = n, e
        else:
            self.n += dn / d * step
            self.e += de / d * step
        dz = alt - self.alt
        zstep = self.climb * self.dt
        self.alt = alt if abs(dz) <= zstep else self.alt + math.copysign(zstep, dz)
        if self.alt > 0.05:
            self.landed = False
        return d <= step and abs(dz) <= zstep

    def _descend(self) -> bool:
        self.alt = max(0.0, self.alt - self.climb * self.dt)
        if self.alt <= 0.0:
            self.landed = True
            self._disarm()  # both autopilots disarm after landing
            return True
        return False

    def _fly(self) -> None:
        if not self.armed:
            return
        if self._rtl is not None:
            self._fly_rtl()
            return
        if self._land_target is not None:
            if self._move(*self._land_target, self.alt):
                self._descend()
            return
        if self._guided_target is not None:
            self._move(*self._guided_target)
            return
        if self.mode in ("AUTO", "AUTO.MISSION") and self.mission_running:
            self._fly_mission()

    def _fly_rtl(self) -> None:
        r = self._rtl
        assert r is not None
        n, e = r["target"]
        if r["phase"] == "climb":
            if self.landed:
                self._rtl = None
                return
            if self._move(self.n, self.e, max(self.alt, self.rtl_alt)):
                r["phase"] = "return"
        elif r["phase"] == "return":
            if self._move(n, e, self.alt):
                r["phase"] = "land"
        elif self._descend():
            self._rtl = None
            if self.mission_running:
                self.mission_running = False

    def _complete(self, it: _Item) -> None:
        """The item is done: MISSION_ITEM_REACHED (with the faults on it) and the next item."""
        lat, lon = self.lat_lon
        self.reached.append((it.seq, lat, lon, self.t))
        self._reached_total += 1
        lost = False
        if it.command == mav.MAV_CMD_NAV_WAYPOINT:
            self._waypoints_reached += 1
            lost = self._waypoints_reached in self.faults.lose_reached
        msg = self.conn.mav.mission_item_reached_encode(it.seq)
        if not lost:
            if self.faults.delay_reached_s > 0:
                self._pending.append((self.t + self.faults.delay_reached_s, msg))
            else:
                self._send(msg)
            if self.faults.duplicate_reached_s is not None:
                self._pending.append((self.t + self.faults.duplicate_reached_s, msg))
        f = self.faults
        if f.silent_after_reached is not None and self._reached_total >= f.silent_after_reached:
            if self._silent_since is None:
                self._silent_since = time.monotonic()
        self.cur += 1
        self._hold_until = None
        self._send_current()

    def _fly_mission(self) -> None:
        if self._min_alt_climb:  # PX4: no takeoff item, climb to the minimum altitude first
            if self._move(self.n, self.e, 2.5):
                self._min_alt_climb = False
            return
        for _ in range(len(self.mission) + 1):  # DO items run at once, then one nav item moves
            if self.cur >= len(self.mission):
                if self.px4:
                    self.mode = "AUTO.LOITER"
                self.mission_running = False  # mission complete: hover where it is
                return
            it = self.mission[self.cur]
            if it.command in _DO:
                if it.command in (mav.MAV_CMD_DO_DIGICAM_CONTROL, mav.MAV_CMD_IMAGE_START_CAPTURE):
                    self.photos.append((*self.lat_lon, it.seq))
                self._complete(it)
                continue
            break
        else:
            return
        cmd = it.command
        if cmd == mav.MAV_CMD_NAV_TAKEOFF:
            alt = self._item_alt(it)
            if self.px4 and not self.landed:  # PX4 flies an airborne takeoff to its position
                if self._move(*self._to_ne(it.lat, it.lon), alt):
                    self._complete(it)
            elif self.alt >= alt - 0.05 and not self.landed:
                self._complete(it)  # ArduCopter: already above the takeoff altitude
            elif self._move(self.n, self.e, alt):
                self._complete(it)
        elif cmd in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_LOITER_TIME):
            if self.landed:
                return  # no takeoff ever happened: ArduPilot would not be here
            if self._hold_until is None:
                if self._move(*self._to_ne(it.lat, it.lon), self._item_alt(it)):
                    hold = it.params[0] if self.px4 else float(int(it.params[0]))  # whole seconds in ArduCopter
                    self._hold_until = self.t + max(hold, 0.0)
            if self._hold_until is not None and self.t + 1e-9 >= self._hold_until:
                self._complete(it)
        elif cmd == mav.MAV_CMD_NAV_LAND:
            if self._move(*self._to_ne(it.lat, it.lon), self.alt) and self._descend():
                self.reached.append((it.seq, *self.lat_lon, self.t))
                self._send(self.conn.mav.mission_item_reached_encode(it.seq))
        elif cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if self.px4:
                self.mode = "AUTO.RTL"
                self.mission_running = False
            self._start_rtl()
        elif cmd == mav.MAV_CMD_NAV_LOITER_UNLIM:
            self._move(*self._to_ne(it.lat, it.lon), self._item_alt(it))

    # -------------------------------------------------------------- telemetry
    def _send_home(self) -> None:
        if self.home is None:
            return
        lat, lon = self._to_latlon(*self.home)
        self._send(self.conn.mav.home_position_encode(round(lat * 1e7), round(lon * 1e7),
                                                      round(self.home_amsl * 1000), 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                                      int(self.t * 1e6)))

    def _send_current(self) -> None:
        state = (mav.MISSION_STATE_ACTIVE if self.mission_running
                 else mav.MISSION_STATE_NOT_STARTED if self.mission else mav.MISSION_STATE_NO_MISSION)
        self._send(self.conn.mav.mission_current_encode(min(self.cur, 65535), len(self.mission), state, 0))

    def _heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.mode in ("AUTO", "GUIDED", "LOITER", "RTL") or self.mode.startswith("AUTO."):
            base |= mav.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= mav.MAV_MODE_FLAG_SAFETY_ARMED
        status = mav.MAV_STATE_ACTIVE if (self.armed and not self.landed) else mav.MAV_STATE_STANDBY
        autopilot = mav.MAV_AUTOPILOT_PX4 if self.px4 else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        self._send(self.conn.mav.heartbeat_encode(mav.MAV_TYPE_QUADROTOR, autopilot, base, self.custom_mode, status))

    def _telemetry(self) -> None:
        f = self.faults
        if self.t >= self._next_hb:
            self._next_hb = self.t + 1.0
            self._heartbeat()
        lat, lon = self.lat_lon
        self._positions += 1
        k = self._positions
        if k in f.glitch_at:
            self._glitch_left = f.glitch_len
        if k in f.zero_fix_at:
            plat, plon = 0.0, 0.0
        elif self._glitch_left > 0:
            self._glitch_left -= 1
            plat, plon = self._to_latlon(self.n + f.glitch_m, self.e)
        else:
            plat, plon = lat, lon
        amsl = self.home_amsl + self.alt
        self._send(self.conn.mav.global_position_int_encode(int(self.t * 1000), round(plat * 1e7), round(plon * 1e7),
                                                            round(amsl * 1000), round(self.alt * 1000), 0, 0, 0,
                                                            65535))
        if k % 2 == 0:
            self._send(self.conn.mav.gps_raw_int_encode(int(self.t * 1e6), self.gps_fix_type, round(lat * 1e7),
                                                        round(lon * 1e7), round(amsl * 1000), 80, 120, 0, 0,
                                                        12 if self.gps_fix_type >= 3 else 0))
        if self.t >= self._next_slow:
            self._next_slow = self.t + 1.0
            self._send(self.conn.mav.sys_status_encode(0, 0, 0, 200, 15200, 1000, round(self.battery), 0, 0, 0, 0,
                                                       0, 0))
            self._send(self.conn.mav.battery_status_encode(0, mav.MAV_BATTERY_FUNCTION_ALL, mav.MAV_BATTERY_TYPE_LIPO,
                                                           2500, [3800] * 4 + [65535] * 6, 1000, -1, -1,
                                                           round(self.battery)))
            landed = mav.MAV_LANDED_STATE_ON_GROUND if self.landed else mav.MAV_LANDED_STATE_IN_AIR
            self._send(self.conn.mav.extended_sys_state_encode(mav.MAV_VTOL_STATE_UNDEFINED, landed))
            self._send_current()
        self._foreign_telemetry()

    def _foreign_telemetry(self) -> None:
        fc = self._foreign
        if fc is None or self._silent:
            return
        k = self._positions
        # another vehicle 6.7 km to the north-east, flying its own mission
        lat, lon = self._to_latlon(4700.0 + 3.0 * (k % 500), 4800.0)
        try:
            if k % 10 == 0:
                fc.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                      mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED, 3,
                                      mav.MAV_STATE_ACTIVE)
            fc.mav.global_position_int_send(int(self.t * 1000), round(lat * 1e7), round(lon * 1e7), 150000, 20000,
                                            0, 0, 0, 65535)
            if k % 7 == 0:
                fc.mav.mission_item_reached_send((k // 7) % 40)
                fc.mav.mission_current_send((k // 7) % 40 + 1, 0, 0, 0)
        except OSError:
            pass


def _point_in_ring(lat: float, lon: float, ring: Sequence[tuple[float, float]]) -> bool:
    """Even-odd rule, latitude/longitude as plane coordinates (fine at field scale)."""
    inside = False
    j = len(ring) - 1
    for i in range(len(ring)):
        yi, xi = ring[i]
        yj, xj = ring[j]
        if (yi > lat) != (yj > lat) and lon < (xj - xi) * (lat - yi) / (yj - yi) + xi:
            inside = not inside
        j = i
    return inside
