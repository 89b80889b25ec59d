"""A live autopilot as a :class:`~fieldscout.mission.vehicle.Vehicle`, over MAVLink (pymavlink).

:class:`MavlinkVehicle` flies the mission loop's plans on an ArduCopter or PX4 multicopter:

1. **Connect**: wait for the autopilot's HEARTBEAT, learn its system and component id (or take
   the ones given) and, from ``HEARTBEAT.autopilot`` and ``.type``, its personality
   (:func:`fieldscout.autopilot.autopilot_from_heartbeat`); from then on every message from
   another system or component is ignored. A second autopilot heard on the link is an error
   unless ``target_system`` says which one to fly.
2. **Pre-flight** (at the first plan): a 3D GPS fix (``GPS_RAW_INT.fix_type >= 3``), the battery
   (``SYS_STATUS`` / ``BATTERY_STATUS``) at ``takeoff_battery_pct`` or more, and the home position
   (``HOME_POSITION``, asked for with ``MAV_CMD_REQUEST_MESSAGE``) near the launch plot.
3. **Upload** the geofence (``MAV_MISSION_TYPE_FENCE``, :func:`fieldscout.geo.fence_rings`), the
   rally points (``MAV_MISSION_TYPE_RALLY``) and the plan (:func:`fieldscout.autopilot.build_mission`:
   home at sequence 0 for ArduPilot, a takeoff, a waypoint with a hold and a camera trigger per
   plot, a return). Every ``MISSION_ACK`` other than ACCEPTED raises
   :class:`~fieldscout.errors.AutopilotRefusedError` naming the ``MAV_MISSION_RESULT``.
4. **Arm and start**: ArduCopter: GUIDED (``MAV_CMD_DO_SET_MODE``, custom mode 4), arm
   (``MAV_CMD_COMPONENT_ARM_DISARM``), ``MAV_CMD_MISSION_START`` (params 0, 0: ArduCopter denies
   any other) which enters AUTO and takes off. PX4: AUTO.LOITER (main 4, sub 3), arm,
   AUTO.MISSION (main 4, sub 4). With ``arm=False`` the pilot arms (RC or ground station) and
   fieldscout waits for the armed flag of ``HEARTBEAT.base_mode`` before it starts. Every
   COMMAND_ACK other than ACCEPTED raises :class:`~fieldscout.errors.AutopilotRefusedError`
   naming the command, the ``MAV_RESULT`` and the autopilot's last STATUSTEXT.
5. **Fly**: each plot is a waypoint of the uploaded plan. A plot is photographed (``fly_to``
   returns) when the vehicle's *measured* positions show it held within ``tolerance_m`` of the
   plot centre and the autopilot says the waypoint is done: ``MISSION_ITEM_REACHED`` for its
   sequence, or, when that message is lost, ``MISSION_CURRENT`` moving past it. Reached and
   current messages count only for the upload they belong to: after each upload they are ignored
   until ``MISSION_CURRENT`` shows the new plan running. A plot the loop drops is skipped with
   ``MISSION_SET_CURRENT``; a new plan (a replan) is uploaded in flight without a takeoff and
   started at its first plot. Positions that cannot be true are not counted: no 3D fix, (0, 0),
   or a jump faster than ``max_speed_m_s``; distances are geodesic
   (:func:`fieldscout.geo.geodesic_m`).
6. **Return**: before each leg the budget rule (:func:`fieldscout.costs.affordable`) is checked
   with the way home kept in reserve *whatever the cost model* (``cost_model.with_return_reserve()``),
   and the battery against ``min_battery_pct``; when either fails the vehicle is sent home
   (``MAV_CMD_NAV_RETURN_TO_LAUNCH``, its COMMAND_ACK checked and the RTL mode confirmed, retried,
   then a mode change to RTL, else :class:`~fieldscout.errors.AutopilotRefusedError`) and
   :class:`~fieldscout.errors.BudgetExceededError` is raised. :meth:`MavlinkVehicle.close` (and
   leaving a ``with`` block, normally or by an exception) does the same at the end of the mission
   and waits for the landing. If the link is silent for ``link_timeout_s``, fieldscout waits
   ``link_recover_s`` for it; if it comes back the vehicle is sent home; either way
   :class:`~fieldscout.errors.LinkLostError` is raised and the journal keeps the mission for
   ``--resume``.

The vehicle keeps its accounts from what it measures: metres flown between accepted fixes
(horizontal), joules at the cost model's rates, and photos.
"""

from __future__ import annotations

import itertools
import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np

from ..autopilot import Autopilot, MissionItem, autopilot_from_heartbeat, build_mission, fence_items, rally_items
from ..autopilot import survey_seqs as _survey_seqs
from ..costs import CostModel, affordable
from ..errors import (
    AutopilotRefusedError,
    BudgetExceededError,
    FieldscoutError,
    InputError,
    LinkLostError,
    PreflightError,
    VehicleError,
)
from ..geo.export import fence_rings
from ..geo.field import GeoField, geodesic_m
from .vehicle import VehicleAccounts

__all__ = ["REPLAN_HOLD_S", "Arrival", "LinkLostError", "MavlinkVehicle"]

log = logging.getLogger(__name__)

# ArduCopter's Mode::Number and PX4's (main, sub) modes (px4_custom_mode.h) that fieldscout uses.
_AP_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL", 7: "CIRCLE",
             9: "LAND", 16: "POSHOLD", 17: "BRAKE", 21: "SMART_RTL"}
_AP_GUIDED, _AP_AUTO, _AP_RTL = 4, 3, 6
_PX4_MODES = {(1, 0): "MANUAL", (2, 0): "ALTCTL", (3, 0): "POSCTL", (4, 1): "AUTO.READY", (4, 2): "AUTO.TAKEOFF",
              (4, 3): "AUTO.LOITER", (4, 4): "AUTO.MISSION", (4, 5): "AUTO.RTL", (4, 6): "AUTO.LAND",
              (5, 0): "ACRO", (6, 0): "OFFBOARD", (7, 0): "STABILIZED"}
_PX4_LOITER, _PX4_MISSION, _PX4_RTL = (4, 3), (4, 4), (4, 5)
_RETURNING = {"RTL", "LAND", "SMART_RTL", "AUTO.RTL", "AUTO.LAND"}
_IN_MISSION = {"AUTO", "AUTO.MISSION"}
#: vehicle seconds of re-planning above which the vehicle holds instead of flying on along the old
#: plan (the last re-plan's time is the forecast); a hold costs a stop and a start, no distance
REPLAN_HOLD_S = 1.0
_CAMERA_COMMANDS = {203, 2000}  # MAV_CMD_DO_DIGICAM_CONTROL, MAV_CMD_IMAGE_START_CAPTURE

_GCS_SYSTEM, _GCS_COMPONENT = 255, 190  # MAV_COMP_ID_MISSIONPLANNER, as ground stations identify
_MAV_TYPE_GCS = 6
_MAV_AUTOPILOT_INVALID = 8
_NOT_AUTOPILOTS = {_MAV_TYPE_GCS, 18, 26, 27, 30, 31, 32, 33, 34, 35, 36}  # GCS, onboard controller, camera...


class _Landed(VehicleError):
    """The vehicle landed and disarmed (its plan's own return) before fieldscout sent it on."""


@dataclass(frozen=True)
class Arrival:
    """One photographed plot: where and when the vehicle was confirmed over it.

    Attributes
    ----------
    plot : int
    seq : int
        The waypoint's mission sequence.
    lat, lon : float
        The measured position closest to the plot centre during the hold.
    time_boot_ms : int
        The vehicle's clock at that fix (camera plug-ins match photos by it).
    error_m : float
        Distance from that fix to the plot centre.
    held_s : float
        How long (vehicle time) the vehicle stayed within the tolerance.
    confirmed_by : str
        ``"reached"`` (MISSION_ITEM_REACHED) or ``"current"`` (MISSION_CURRENT moved past it, the
        reached message lost).
    """

    plot: int
    seq: int
    lat: float
    lon: float
    time_boot_ms: int
    error_m: float
    held_s: float
    confirmed_by: str


@dataclass
class _Upload:
    """One uploaded plan: its items, plots and the evidence gathered about each waypoint."""

    items: list[MissionItem]
    plots: list[int]
    seqs: list[int]
    centres: np.ndarray  # (n, 2) lat, lon
    return_seq: int
    generation: int
    more: bool = False  # the plan goes on beyond these plots (the autopilot stores no more)
    live: bool = False  # MISSION_CURRENT has shown this plan running
    reached: set[int] = field(default_factory=set)
    current: int = -1  # the largest MISSION_CURRENT.seq seen while live
    # per waypoint index: [run start ms, run end ms, best run ms, best error m, best fix]
    dwell: dict[int, list[Any]] = field(default_factory=dict)


class MavlinkVehicle(VehicleAccounts):
    """Fly a real (or emulated) MAVLink multicopter over a field, plan by plan.

    Parameters
    ----------
    connection : str
        pymavlink connection string: ``"udp:127.0.0.1:14550"`` (listen, as for SITL or a
        telemetry radio bridged by MAVProxy), ``"tcp:127.0.0.1:5760"``, ``"/dev/ttyACM0"``...
    field : GeoField
        The field's grid and georeference (plot index <-> lat/lon).
    cost_model, budget, launch
        As for the simulator: the budget in the cost model's unit and the launch plot (home).
        The vehicle keeps the way home in reserve whatever the cost model.
    autopilot : str, optional
        ``"ardupilot-copter"`` or ``"px4"``; default what the HEARTBEAT says (a contradiction is
        an error).
    altitude_m, hold_s, camera, return_mode
        As for :func:`fieldscout.autopilot.build_mission`.
    fence : {"hull", "boundary", "none"}
        Geofence uploaded before take-off (see :func:`fieldscout.geo.fence_rings`); ``"none"``
        leaves the vehicle's own fence alone.
    fence_margin_m : float
    rally_plots : sequence of int, optional
        Plots uploaded as rally points; default the launch plot (which also replaces rally points
        left from another field).
    arm : bool
        Arm the vehicle (default). ``False``: the pilot arms it; fieldscout checks the armed flag
        (``HEARTBEAT.base_mode``), waiting up to ``arm_wait_s``, and then starts the mission.
    takeoff_battery_pct, min_battery_pct : float or None
        Battery needed to take off, and below which the vehicle is sent home; ``None`` skips the
        check (a vehicle that reports no battery level).
    gps_error_m : float
        Expected GPS error; the photo tolerance is half a plot (its shorter side) plus this (or
        ``tolerance_m``).
    tolerance_m : float, optional
    max_speed_m_s : float
        A fix implying a faster flight than this is a glitch and not counted.
    launch_tolerance_m : float, optional
        Largest distance between the vehicle's home and the launch plot centre (default 25 m,
        at least two plots along their longer side).
    timeout_s, retries : float, int
        Wait for each reply of the mission and command protocols before resending, and resends.
    link_timeout_s : float
        Silence after which the link counts as lost.
    link_recover_s : float
        How long to wait for a lost link to come back (to send the vehicle home).
    preflight_timeout_s, arm_wait_s, land_timeout_s, connect_timeout_s : float
        Wall-clock limits for the pre-flight checks, the pilot arming, the landing after the
        mission and the first HEARTBEAT.
    arrive_timeout_s : float
        Longest wall-clock wait for one plot (a vehicle-time limit from the leg's length applies too).
    linger_s : float
        Each uploaded plan ends with a loiter of this long over its last plot, then the return: the
        vehicle waits there for the next plan (while the loop decides and uploads it) and still
        comes home alone if fieldscout or the link stops. At least three times as long as an
        upload of the rest of the plan takes at the rate of the longest upload so far (in vehicle
        time: the emulator runs faster than the wall clock), at most ten times ``linger_s``: 500
        items over a telemetry radio take tens of seconds.
    target_system, target_component : int, optional
        The autopilot's ids; default those of the first autopilot HEARTBEAT.
    discover_s : float
        How long to listen for a second autopilot after the first HEARTBEAT.
    max_items : int, optional
        Most mission items the autopilot stores (an ArduPilot without SD-card mission storage
        holds about 700). A plan longer than that is uploaded in windows: the next window goes up
        as the vehicle flies to the last plot of the one before. Default: unknown until the
        autopilot refuses an upload with MAV_MISSION_NO_SPACE; it is then the count its
        STATUSTEXT names (``Only N items are supported``), else half the refused upload.

    Attributes
    ----------
    autopilot : Autopilot
    home : (float, float, float) or None
        Latitude, longitude and altitude AMSL of the vehicle's home.
    arrivals : list of Arrival
    uploads, resends, rejected_fixes : int
    upload_holds : int
        In-flight uploads during which the vehicle was held in place (see ``follow_plan``).
    replan_holds : int
        Re-plans during which the vehicle was held in place (see ``expect_replan``).
    statustexts : deque of str
    """

    def __init__(self, connection: str, field: GeoField, cost_model: CostModel, budget: float, launch: int, *,
                 autopilot: str | None = None, altitude_m: float = 20.0, hold_s: float = 4.0, camera: str = "auto",
                 return_mode: str = "rtl", fence: str = "hull", fence_margin_m: float = 10.0,
                 rally_plots: Sequence[int] | None = None, arm: bool = True,
                 takeoff_battery_pct: float | None = 60.0, min_battery_pct: float | None = 30.0,
                 gps_error_m: float = 2.5, tolerance_m: float | None = None, max_speed_m_s: float = 30.0,
                 launch_tolerance_m: float | None = None, timeout_s: float = 1.0, retries: int = 5,
                 link_timeout_s: float = 5.0, link_recover_s: float = 10.0, preflight_timeout_s: float = 30.0,
                 arm_wait_s: float = 120.0, land_timeout_s: float = 300.0, connect_timeout_s: float = 30.0,
                 arrive_timeout_s: float = 600.0, linger_s: float = 30.0, target_system: int | None = None,
                 target_component: int | None = None, discover_s: float = 1.0, max_items: int | None = None):
        from pymavlink.dialects.v20 import common as mav

        from ..autopilot.link import mavlink2_connection

        # a live vehicle always keeps the way home, whatever the simulation's model did
        super().__init__(field.grid, cost_model.with_return_reserve(), budget, launch)
        self.field = field
        self.mission_cost_model = cost_model
        self.altitude_m = float(altitude_m)
        self.hold_s = float(hold_s)
        self.camera = camera
        self.return_mode = return_mode
        self.fence = fence
        self.fence_margin_m = float(fence_margin_m)
        self.rally_plots = [self._launch] if rally_plots is None else [int(p) for p in rally_plots]
        self.arm = bool(arm)
        self.takeoff_battery_pct = takeoff_battery_pct
        self.min_battery_pct = min_battery_pct
        self.tolerance_m = (float(tolerance_m) if tolerance_m is not None
                            else field.grid.shortest_side_m / 2 + gps_error_m)
        self.gps_error_m = float(gps_error_m)
        self.max_speed_m_s = float(max_speed_m_s)
        self.launch_tolerance_m = (float(launch_tolerance_m) if launch_tolerance_m is not None
                                   else max(25.0, 2 * max(field.grid.spacing_m)))
        self.timeout_s, self.retries = float(timeout_s), int(retries)
        self.link_timeout_s, self.link_recover_s = float(link_timeout_s), float(link_recover_s)
        self.preflight_timeout_s, self.arm_wait_s = float(preflight_timeout_s), float(arm_wait_s)
        self.land_timeout_s, self.arrive_timeout_s = float(land_timeout_s), float(arrive_timeout_s)
        self.linger_s = float(linger_s)
        self._mav = mav
        self._launch_ll = self._centres([self._launch])[0]

        # what the vehicle reports
        self.autopilot: Autopilot | None = None
        self.home: tuple[float, float, float] | None = None
        self.arrivals: list[Arrival] = []
        self.statustexts: deque[str] = deque(maxlen=50)
        self._texts: deque[tuple[float, str]] = deque(maxlen=10)
        self._armed = False
        self._mode: str = "?"
        self._custom_mode = 0
        self._fix_type = 0
        self._battery: float | None = None
        self._rel_alt = 0.0
        self._fix: tuple[float, float, int] | None = None  # last accepted (lat, lon, time_boot_ms)
        self._counted: tuple[float, float] | None = None  # last point the distance was counted to
        self._vehicle_ms = 0
        self._clock0: tuple[float, int] | None = None  # wall and vehicle time of the first fix
        self._item_wall_s = 0.0  # wall seconds an uploaded item took, in the longest upload so far
        self._timed_items = 1
        self._jump_run: list[tuple[float, float, int]] = []
        self.rejected_fixes = 0
        self.foreign_messages = 0
        self.uploads = 0
        self.upload_holds = 0
        self.replan_holds = 0
        self._held: str | None = None  # the hold mode fieldscout put the vehicle in, until the next plan starts
        self._replan_t0: float | None = None
        self._replan_wall_s = 0.0  # the last re-plan's computing, wall seconds
        self.resends = 0
        self._upload: _Upload | None = None
        self.max_items = None if max_items is None else int(max_items)
        if self.max_items is not None and self.max_items < 1:
            raise InputError(f"max_items must be at least 1, got {max_items}")
        self._plan: list[int] = []  # the loop's plan still to fly; the upload may hold its first window only
        self._generation = 0
        self._cursor = 0
        self._started = False
        self._counting = False
        self._fence_sent = False
        self._pilot_override = False
        self._link_dead = False
        self._recovering = False
        self._closed = False
        self._expect_current = -1

        self.conn = mavlink2_connection(connection, source_system=_GCS_SYSTEM, source_component=_GCS_COMPONENT)
        self._send_lock = threading.Lock()
        self._stop_beat = threading.Event()
        self._last_heard = time.monotonic()
        try:
            self.target = self._discover(target_system, target_component, connect_timeout_s, discover_s)
            hb_ap = autopilot_from_heartbeat(*self._hb_kind)
            self.autopilot = hb_ap
            if autopilot is not None and str(autopilot) != hb_ap.value:
                raise InputError(f"autopilot {autopilot!r} was asked for but the vehicle's HEARTBEAT says "
                                 f"{hb_ap.value!r}")
            if not hb_ap.hovers:
                raise InputError(f"{hb_ap.value}: fieldscout flies multicopters live (stop-and-shoot photos); "
                                 "export the mission to a file for a plane")
        except BaseException:
            self.conn.close()
            raise
        self._beat = threading.Thread(target=self._heartbeats, daemon=True, name="fieldscout-gcs-heartbeat")
        self._beat.start()
        self._request_streams()

    # =================================================================== link
    def _send(self, name: str, *args: Any) -> None:
        with self._send_lock:
            getattr(self.conn.mav, f"{name}_send")(*args)

    def _heartbeats(self) -> None:
        """A ground station's HEARTBEAT at 1 Hz: the autopilot's GCS failsafe listens for it."""
        while not self._stop_beat.wait(1.0):
            try:
                self._send("heartbeat", _MAV_TYPE_GCS, _MAV_AUTOPILOT_INVALID, 0, 0, self._mav.MAV_STATE_ACTIVE)
            except OSError:  # pragma: no cover - the link went away; the main thread will notice
                pass

    def _discover(self, sysid: int | None, compid: int | None, timeout: float,
                  discover_s: float) -> tuple[int, int]:
        """The (system, component) of the autopilot on this link."""
        deadline = time.monotonic() + timeout
        found: tuple[int, int] | None = None
        others: set[int] = set()
        listen_until = None
        while True:
            now = time.monotonic()
            limit = deadline if listen_until is None else listen_until
            if now >= limit:
                break
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(0.2, limit - now))
            if msg is None:
                continue
            if msg.autopilot == _MAV_AUTOPILOT_INVALID or msg.type in _NOT_AUTOPILOTS:
                continue
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if sysid is not None and (src[0] != sysid or (compid is not None and src[1] != compid)):
                continue
            if found is None:
                found = src
                self._hb_kind = (int(msg.autopilot), int(msg.type))
                self._on_heartbeat(msg)
                listen_until = time.monotonic() + (discover_s if sysid is None else 0.0)
            elif src[0] != found[0]:
                others.add(src[0])
        if found is None:
            who = f"system {sysid}" if sysid is not None else "an autopilot"
            raise LinkLostError(f"no HEARTBEAT from {who} within {timeout:.0f} s on this link")
        if others:
            raise PreflightError(f"more than one autopilot talks on this link (systems {found[0]} and "
                                 f"{', '.join(map(str, sorted(others)))}); pass target_system to say which to fly")
        self._last_heard = time.monotonic()
        return found

    def _request_streams(self) -> None:
        """Ask for the telemetry fieldscout needs (a vehicle whose streams are off sends none)."""
        m = self._mav
        for msg_id, hz in ((m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5), (m.MAVLINK_MSG_ID_GPS_RAW_INT, 2),
                           (m.MAVLINK_MSG_ID_SYS_STATUS, 1), (m.MAVLINK_MSG_ID_MISSION_CURRENT, 1),
                           (m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1)):
            try:
                self._command(m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
            except LinkLostError:
                raise
            except VehicleError as exc:  # refused, or an older firmware that does not answer it
                log.warning("%s (its default rate is used)", exc)

    def _pump(self, timeout: float) -> Any:
        """Read one message (waiting at most ``timeout``), update the state; return it if it
        came from the vehicle."""
        msg = self.conn.recv_match(blocking=True, timeout=max(timeout, 0.0))
        now = time.monotonic()
        if msg is None or msg.get_type() == "BAD_DATA":
            if now - self._last_heard > self.link_timeout_s and not self._recovering:
                self._link_lost(now - self._last_heard)
            return None
        if (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            self.foreign_messages += 1  # another system, or a component we do not fly
            return None
        self._last_heard = now
        handler = getattr(self, f"_on_{msg.get_type().lower()}", None)
        if handler is not None:
            handler(msg)
        return msg

    def _wait(self, kinds: Sequence[str], timeout: float, match: Callable[[Any], bool] | None = None) -> Any:
        """The next message from the vehicle of one of ``kinds`` (and ``match``), or None."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self._pump(min(left, 0.2))
            if msg is not None and msg.get_type() in kinds and (match is None or match(msg)):
                return msg

    def _wait_until(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self._pump(min(left, 0.2))
        return True

    def _for_us(self, msg: Any) -> bool:
        target = getattr(msg, "target_system", 0)
        return target in (0, _GCS_SYSTEM)

    def _link_lost(self, silence: float) -> None:
        """The link is silent: wait for it, send the vehicle home if it comes back, and raise."""
        self._recovering = True
        try:
            log.warning("no MAVLink message from the vehicle for %.1f s; waiting %.0f s for the link",
                        silence, self.link_recover_s)
            deadline = time.monotonic() + self.link_recover_s
            heard = False
            while time.monotonic() < deadline:
                if self._pump(0.2) is not None:
                    heard = True
                    break
            if not heard:
                self._link_dead = True
                note = (f"it did not come back within {self.link_recover_s:.0f} s: the autopilot's own failsafe "
                        "must bring the vehicle home")
            elif self._started and self._armed:
                try:
                    self.return_to_launch()
                    note = "the link came back and the vehicle is returning to launch (RTL acknowledged)"
                except VehicleError as exc:
                    note = f"the link came back but the return failed: {exc}"
            else:
                note = "the link came back"
        finally:
            self._recovering = False
        raise LinkLostError(f"no MAVLink message from the vehicle for {silence:.1f} s mid-mission; {note}; the "
                            "journal keeps the mission, to resume it")

    # ============================================================== handlers
    def _on_heartbeat(self, msg: Any) -> None:
        self._armed = bool(msg.base_mode & self._mav.MAV_MODE_FLAG_SAFETY_ARMED)
        self._custom_mode = int(msg.custom_mode)
        self._mode = self._mode_name(int(msg.autopilot), self._custom_mode)

    @staticmethod
    def _mode_name(autopilot: int, custom: int) -> str:
        if autopilot == 12:  # MAV_AUTOPILOT_PX4
            return _PX4_MODES.get(((custom >> 16) & 0xFF, (custom >> 24) & 0xFF), f"PX4 mode {custom:#x}")
        return _AP_MODES.get(custom, f"mode {custom}")

    def _on_gps_raw_int(self, msg: Any) -> None:
        self._fix_type = int(msg.fix_type)

    def _on_sys_status(self, msg: Any) -> None:
        if msg.battery_remaining >= 0:
            self._battery = float(msg.battery_remaining)

    def _on_battery_status(self, msg: Any) -> None:
        if msg.battery_remaining >= 0:
            self._battery = float(msg.battery_remaining)

    def _on_home_position(self, msg: Any) -> None:
        self.home = (msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0)

    def _on_statustext(self, msg: Any) -> None:
        text = msg.text if isinstance(msg.text, str) else bytes(msg.text).decode(errors="replace")
        text = text.rstrip("\x00").strip()
        self.statustexts.append(text)
        self._texts.append((time.monotonic(), text))
        log.info("autopilot: %s", text)

    def _on_mission_current(self, msg: Any) -> None:
        u = self._upload
        if u is None:
            return
        total = int(getattr(msg, "total", 0) or 0)
        if total and total != len(u.items):
            return  # the count of another (older) upload
        if not u.live:
            if msg.seq == self._expect_current:
                u.live = True
            else:
                return
        u.current = max(u.current, int(msg.seq)) if msg.seq <= len(u.items) else u.current

    def _on_mission_item_reached(self, msg: Any) -> None:
        u = self._upload
        if u is not None and u.live:
            u.reached.add(int(msg.seq))

    def _on_global_position_int(self, msg: Any) -> None:
        self._rel_alt = msg.relative_alt / 1000.0
        self._track(msg.lat / 1e7, msg.lon / 1e7, int(msg.time_boot_ms))

    # ============================================================== positions
    def _centres(self, plots: Sequence[int]) -> np.ndarray:
        """(n, 2) latitude, longitude of plot centres."""
        return self.field.centres_lonlat(np.asarray(plots, dtype=np.int64))[:, ::-1]

    def _plausible(self, lat: float, lon: float) -> str | None:
        """Why this fix cannot be true, or None."""
        if self._fix_type < 3:
            return f"GPS fix type {self._fix_type} (no 3D fix)"
        if (lat == 0.0 and lon == 0.0) or not (abs(lat) <= 90 and abs(lon) <= 180):
            return f"position ({lat}, {lon})"
        return None

    def _track(self, lat: float, lon: float, t_ms: int) -> None:
        why = self._plausible(lat, lon)
        if why is not None:
            self.rejected_fixes += 1
            log.debug("fix rejected: %s", why)
            return
        last = self._fix
        if last is None:
            ref = self.home[:2] if self.home is not None else tuple(self._launch_ll)
            if float(geodesic_m(ref[0], ref[1], lat, lon)) > 5000.0:
                self.rejected_fixes += 1  # kilometres from the field: not a place to start counting from
                return
            self._accept(lat, lon, t_ms, 0.0)
            return
        if t_ms <= last[2]:
            return  # a duplicate or an older fix arriving late: nothing new
        step = float(geodesic_m(last[0], last[1], lat, lon))
        dt = (t_ms - last[2]) / 1000.0
        if step > self.max_speed_m_s * dt + self.gps_error_m:
            self.rejected_fixes += 1
            self._jump_run.append((lat, lon, t_ms))
            if self._consistent_run():
                log.warning("the position jumped %.0f m and stayed there for %d fixes: following it (not counted)",
                            step, len(self._jump_run))
                self._counted = None
                self._accept(lat, lon, t_ms, 0.0)
            return
        self._accept(lat, lon, t_ms, step)

    def _consistent_run(self) -> bool:
        """Eight rejected fixes in a row that agree with each other: the earlier fix was the glitch."""
        run = self._jump_run
        if len(run) < 8:
            return False
        for (a, b, t1), (c, d, t2) in itertools.pairwise(run):
            if t2 <= t1 or float(geodesic_m(a, b, c, d)) > self.max_speed_m_s * (t2 - t1) / 1000 + self.gps_error_m:
                self._jump_run = run[-1:]
                return False
        return True

    def _accept(self, lat: float, lon: float, t_ms: int, step: float) -> None:
        self._jump_run = []
        self._fix = (lat, lon, t_ms)
        self._vehicle_ms = t_ms
        if self._clock0 is None:
            self._clock0 = (time.monotonic(), t_ms)
        if self._counting:
            if self._counted is None:
                self._counted = (lat, lon)
            else:
                metres = float(geodesic_m(self._counted[0], self._counted[1], lat, lon))
                if metres >= 0.5:  # hovering GPS jitter is not flight
                    self._distance += metres
                    self._energy += self.cost_model.energy_per_m_j * metres
                    self._counted = (lat, lon)
        u = self._upload
        if u is None or not u.live:
            return
        lo = self._cursor
        hi = min(lo + 3, len(u.plots))
        if lo >= hi:
            return
        c = u.centres[lo:hi]
        err = np.atleast_1d(geodesic_m(lat, lon, c[:, 0], c[:, 1]))
        for k, e in zip(range(lo, hi), err.tolist(), strict=True):
            d = u.dwell.setdefault(k, [None, None, -1.0, math.inf, None])
            if e <= self.tolerance_m:
                if d[0] is None:
                    d[0] = t_ms
                d[1] = t_ms
                d[2] = max(d[2], d[1] - d[0])
                if e < d[3]:
                    d[3], d[4] = e, (lat, lon, t_ms)
            else:
                d[0] = None

    # ============================================================ protocols
    def _recent_texts(self, t0: float) -> list[str]:
        """The autopilot's STATUSTEXTs since ``t0`` (monotonic), oldest first."""
        return [t for when, t in self._texts if when >= t0 - 0.5]

    def _texts_since(self, t0: float) -> str:
        recent = self._recent_texts(t0)
        return f" (autopilot: {'; '.join(repr(t) for t in recent[-3:])})" if recent else ""

    def _cmd_name(self, command: int) -> str:
        entry = self._mav.enums["MAV_CMD"].get(command)
        return entry.name if entry is not None else f"MAV_CMD {command}"

    def _result_name(self, result: int) -> str:
        entry = self._mav.enums["MAV_RESULT"].get(result)
        return entry.name if entry is not None else f"MAV_RESULT {result}"

    def _command(self, command: int, *params: float, what: str | None = None) -> None:
        """Send a COMMAND_LONG until its COMMAND_ACK comes; raise on a refusal."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        name = what or self._cmd_name(command)
        t0 = time.monotonic()
        last = None
        for attempt in range(self.retries + 1):
            self._send("command_long", *self.target, command, attempt, *p)
            ack = self._wait(["COMMAND_ACK"], self.timeout_s, lambda a: a.command == command and self._for_us(a))
            while ack is not None and ack.result == self._mav.MAV_RESULT_IN_PROGRESS:
                ack = self._wait(["COMMAND_ACK"], self.timeout_s * 5,
                                 lambda a: a.command == command and self._for_us(a))
            if ack is None:
                self.resends += 1
                continue
            if ack.result == self._mav.MAV_RESULT_ACCEPTED:
                return
            last = ack.result
            if ack.result != self._mav.MAV_RESULT_TEMPORARILY_REJECTED:
                break
            self.resends += 1
            time.sleep(min(self.timeout_s, 0.2))  # TEMPORARILY_REJECTED: it may pass in a moment
        if last is None:
            raise VehicleError(f"no COMMAND_ACK for {name} after {self.retries + 1} attempts")
        raise AutopilotRefusedError(f"the autopilot refused {name}: {self._result_name(last)}{self._texts_since(t0)}")

    def _upload_items(self, items: Sequence[MissionItem], mission_type: int, what: str) -> None:
        """Upload ``items`` with the MAVLink mission protocol; raise on a MISSION_ACK error."""
        m = self._mav
        count = len(items)
        t0 = time.monotonic()
        for _ in range(self.retries + 1):
            self._send("mission_count", *self.target, count, mission_type)
            if self._serve(items, mission_type, what, t0):
                if mission_type == m.MAV_MISSION_TYPE_MISSION:
                    self.uploads += 1
                if count >= self._timed_items:  # the longest upload times an item best
                    self._timed_items = count
                    self._item_wall_s = (time.monotonic() - t0) / max(count, 1)
                return
            self.resends += 1
        raise VehicleError(f"the {what} upload did not complete after {self.retries + 1} attempts "
                           "(no MISSION_ACK from the vehicle)")

    def _serve(self, items: Sequence[MissionItem], mission_type: int, what: str, t0: float) -> bool:
        m = self._mav
        sent_last = not items
        last_seq = None

        def ours(msg: Any) -> bool:
            return int(getattr(msg, "mission_type", 0)) == mission_type and self._for_us(msg)

        stalls = 0
        while True:
            msg = self._wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], self.timeout_s, ours)
            if msg is None:
                if last_seq is None or stalls >= 2 * self.retries:
                    return False  # nothing requested yet (the count was lost): start again with MISSION_COUNT
                # our item or its next request was lost: send the item again (the autopilot answers with
                # the next request, or re-requests by itself after a second, MissionItemProtocol::update)
                stalls += 1
                self.resends += 1
                self._send("mission_item_int", *items[last_seq].mission_item_int_args(*self.target))
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == m.MAV_MISSION_ACCEPTED:
                    if sent_last:
                        return True
                    continue  # an ACK of an earlier transfer
                if msg.type == m.MAV_MISSION_INVALID_SEQUENCE:
                    continue  # an item sent twice: ArduPilot says so and the transfer goes on
                if msg.type == m.MAV_MISSION_OPERATION_CANCELLED:
                    return False
                entry = m.enums["MAV_MISSION_RESULT"].get(msg.type)
                result = entry.name if entry is not None else f"MAV_MISSION_RESULT {msg.type}"
                item = ""
                if last_seq is not None:
                    it = items[last_seq]
                    item = f" at item {last_seq} ({self._cmd_name(it.command)}, frame {it.frame})"
                raise AutopilotRefusedError(f"the autopilot rejected the {what} upload: {result}{item}"
                                            f"{self._texts_since(t0)}", result=int(msg.type))
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                continue
            self._send("mission_item_int", *items[seq].mission_item_int_args(*self.target))
            last_seq = seq
            sent_last |= seq == len(items) - 1

    def _set_mode(self, name: str) -> None:
        """Set a flight mode by name and wait for the HEARTBEAT to show it."""
        m = self._mav
        base = m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.autopilot is Autopilot.PX4:
            main, sub = next(k for k, v in _PX4_MODES.items() if v == name)
            self._command(m.MAV_CMD_DO_SET_MODE, base, main, sub, what=f"MAV_CMD_DO_SET_MODE {name}")
        else:
            number = next(k for k, v in _AP_MODES.items() if v == name)
            self._command(m.MAV_CMD_DO_SET_MODE, base, number, what=f"MAV_CMD_DO_SET_MODE {name}")
        if not self._wait_until(lambda: self._mode == name, self.timeout_s * (self.retries + 1)):
            raise VehicleError(f"the autopilot acknowledged mode {name} but its HEARTBEAT still says {self._mode}")

    def _start_command(self) -> None:
        """Start (or resume) the uploaded mission."""
        if self.autopilot is Autopilot.PX4:
            self._set_mode("AUTO.MISSION")
        else:
            self._command(self._mav.MAV_CMD_MISSION_START, 0, 0)  # ArduCopter denies first/last item

    # ================================================================ flight
    @property
    def armed(self) -> bool:
        """The armed flag of the vehicle's last HEARTBEAT."""
        return self._armed

    @property
    def mode(self) -> str:
        """The flight mode of the vehicle's last HEARTBEAT."""
        return self._mode

    @property
    def battery_pct(self) -> float | None:
        return self._battery

    @property
    def last_arrival(self) -> Arrival | None:
        """The last photographed plot (a camera plug-in's cue)."""
        return self.arrivals[-1] if self.arrivals else None

    @property
    def home_alt_m(self) -> float | None:
        """Ground altitude AMSL of the vehicle's home (for the mission files)."""
        return None if self.home is None else self.home[2]

    def _build(self, plots: Sequence[int], takeoff: bool) -> list[MissionItem]:
        assert self.home is not None and self.autopilot is not None
        c = self._centres(plots)

        def build(linger_s: float) -> list[MissionItem]:
            return build_mission(c[:, 0], c[:, 1], home=self.home, autopilot=self.autopilot,  # type: ignore[arg-type]
                                 altitude_m=self.altitude_m, hold_s=self.hold_s, camera=self.camera,  # type: ignore[arg-type]
                                 return_mode=self.return_mode, takeoff=takeoff, int_frames=True,  # type: ignore[arg-type]
                                 linger_s=linger_s)

        items = build(self.linger_s)
        linger = self._linger_s(len(items))
        return items if linger == self.linger_s else build(linger)

    def _linger_s(self, n_items: int) -> float:
        """The loiter that ends a plan of ``n_items``: long enough for a plan as long to be
        uploaded (the next one, while the vehicle waits), in vehicle seconds."""
        n_items = max(n_items, self._items_of(len(self._plan)))  # the next upload: at most the rest of the plan
        need = 3.0 * self._upload_s(n_items)
        return min(max(self.linger_s, need), 10.0 * self.linger_s)

    def _window(self, plots: Sequence[int], takeoff: bool) -> list[MissionItem]:
        """The items of the longest head of ``plots`` that the autopilot can store."""
        items = self._build(plots, takeoff)
        if self.max_items is None or len(items) <= self.max_items:
            return items
        fixed = len(self._build(plots[:1], takeoff))
        per_plot = len(self._build(plots[:2], takeoff)) - fixed  # items grow by the same count per plot
        if fixed > self.max_items:
            raise AutopilotRefusedError(f"the autopilot stores at most {self.max_items} mission items and a plan "
                                        f"of one plot needs {fixed}")
        n = 1 + (self.max_items - fixed) // max(per_plot, 1)
        items = self._build(plots[:n], takeoff)
        while len(items) > self.max_items:
            n -= 1
            items = self._build(plots[:n], takeoff)
        return items

    def _new_upload(self, plots: Sequence[int], takeoff: bool) -> _Upload:
        while True:
            items = self._window(plots, takeoff)
            try:
                self._upload_items(items, self._mav.MAV_MISSION_TYPE_MISSION, "mission")
                break
            except AutopilotRefusedError as exc:
                if exc.result != self._mav.MAV_MISSION_NO_SPACE or len(_survey_seqs(items)) <= 1:
                    raise
                said = next((m for text in reversed(self._recent_texts(time.monotonic() - 10))
                             if (m := re.search(r"Only (\d+) items", text))), None)
                cap = int(said.group(1)) if said and int(said.group(1)) < len(items) else len(items) // 2
                log.warning("the autopilot stores at most %d mission items (MAV_MISSION_NO_SPACE for %d): "
                            "the plan goes up in windows", cap, len(items))
                self.max_items = cap
        seqs = _survey_seqs(items)
        more = len(seqs) < len(plots)
        plots = [int(p) for p in plots[:len(seqs)]]
        self._generation += 1
        returns = [it.seq for it in items if it.role in ("linger", "return", "land")]
        u = _Upload(items, plots, seqs, self._centres(plots),
                    returns[0] if returns else len(items), self._generation, more)
        self._upload = u
        self._cursor = 0
        return u

    def check_ready(self) -> None:
        """The pre-flight checks of take-off, run now: a caller that is about to replace the
        previous flight's files asks first, so that a vehicle that cannot take off loses nothing.
        Take-off checks again (minutes of planning may lie between)."""
        if not self._airborne:
            self._preflight()

    def _preflight(self) -> None:
        """GPS, battery and home before take-off; raises PreflightError naming what is missing."""
        m = self._mav
        deadline = time.monotonic() + self.preflight_timeout_s
        self._wait_until(lambda: self._fix_type >= 3 or time.monotonic() > deadline, self.preflight_timeout_s)
        if self._fix_type < 3:
            raise PreflightError(f"no 3D GPS fix (GPS_RAW_INT fix type {self._fix_type}); wait for the GPS")
        if self.takeoff_battery_pct is not None:
            self._wait_until(lambda: self._battery is not None, max(deadline - time.monotonic(), self.timeout_s * 3))
            if self._battery is None:
                raise PreflightError("the vehicle reports no battery level (SYS_STATUS/BATTERY_STATUS); pass "
                                     "takeoff_battery_pct=None and min_battery_pct=None to fly without the check")
            if self._battery < self.takeoff_battery_pct:
                raise PreflightError(f"battery at {self._battery:.0f} %, below the {self.takeoff_battery_pct:.0f} % "
                                     "needed to take off")
        self.home = None
        for _ in range(self.retries + 1):
            try:
                self._command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION)
            except AutopilotRefusedError:
                pass  # no home yet (no fix long enough): ask again
            if self._wait_until(lambda: self.home is not None, self.timeout_s):
                break
        if self.home is None:
            raise PreflightError("the vehicle sent no HOME_POSITION (MAV_CMD_REQUEST_MESSAGE 242); is its home set?")
        d = float(geodesic_m(self.home[0], self.home[1], *self._launch_ll))
        if d > self.launch_tolerance_m:
            r, c = self.grid.rowcol(self._launch)
            lat, lon = self._launch_ll
            raise PreflightError(f"the vehicle's home is {d:,.0f} m from the launch plot (row {r}, col {c}, at "
                                 f"{lat:.6f}, {lon:.6f}); carry it there (at most {self.launch_tolerance_m:.0f} m)")

    def _send_fence_and_rally(self) -> None:
        m = self._mav
        if self.fence != "none":
            rings = fence_rings(self.field, launch=self._launch, mode=self.fence, margin_m=self.fence_margin_m)  # type: ignore[arg-type]
            self._upload_items(fence_items(rings, int_frames=True), m.MAV_MISSION_TYPE_FENCE, "geofence")
        c = self._centres(self.rally_plots) if self.rally_plots else np.empty((0, 2))
        self._upload_items(rally_items(c[:, 0], c[:, 1], altitude_m=self.altitude_m, int_frames=True),
                           m.MAV_MISSION_TYPE_RALLY, "rally point")
        self._fence_sent = True

    @property
    def _airborne(self) -> bool:
        return self._armed and self._rel_alt > 1.0

    def _take_off(self, plots: Sequence[int]) -> None:
        """Pre-flight checks, fence and rally, the plan with its takeoff, arm and start."""
        self._pilot_override = False
        self._preflight()
        if not self._fence_sent:
            self._send_fence_and_rally()
        airborne = self._airborne
        u = self._new_upload(plots, takeoff=not airborne)
        first = u.seqs[0]
        if airborne:  # taking over a vehicle in the air (a resumed mission whose vehicle kept hovering)
            self._start_at(u, first)
        else:
            if self.arm:
                self._set_mode("AUTO.LOITER" if self.autopilot is Autopilot.PX4 else "GUIDED")
                self._command(self._mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if not self._wait_until(lambda: self._armed, self.timeout_s * (self.retries + 1)):
                    raise VehicleError("the autopilot acknowledged the arming but its HEARTBEAT is not armed")
            else:
                log.warning("waiting up to %.0f s for the pilot to arm the vehicle", self.arm_wait_s)
                if not self._wait_until(lambda: self._armed, self.arm_wait_s):
                    raise PreflightError(f"the vehicle is not armed (HEARTBEAT base_mode) after "
                                         f"{self.arm_wait_s:.0f} s; with arm=False the pilot arms it before the "
                                         "mission starts")
            self._expect_current = -1
            self._start_command()
            if not self._wait_until(lambda: self._mode in _IN_MISSION, self.timeout_s * (self.retries + 1)):
                raise VehicleError(f"the mission was started but the vehicle stays in {self._mode}"
                                   f"{self._texts_since(time.monotonic() - 5)}")
            u.live = True
        self._started = True
        self._counting = True
        self._counted = None
        if self._fix is not None and float(geodesic_m(self._fix[0], self._fix[1], *self._launch_ll)) \
                <= self.launch_tolerance_m:
            self._position = self._launch  # a new flight starts from the launch plot

    def _start_at(self, u: _Upload, seq: int) -> None:
        """Make ``seq`` the current item and the mission run from there; reached and current
        messages count again once MISSION_CURRENT shows ``seq``."""
        u.live = False
        u.current = -1
        self._expect_current = seq
        self._send("mission_set_current", *self.target, seq)
        # always (re)start: the plan's own return item may have ended the mission a moment ago, and
        # the HEARTBEAT that says so may still be on its way (starting a running mission is a no-op)
        self._start_command()
        if not self._wait_until(lambda: self._mode in _IN_MISSION, self.timeout_s * (self.retries + 1)):
            raise VehicleError(f"the mission was restarted but the vehicle stays in {self._mode}"
                               f"{self._texts_since(time.monotonic() - 5)}")
        for _ in range(self.retries + 1):
            self._send("mission_set_current", *self.target, seq)
            if self._wait_until(lambda: u.live, self.timeout_s):
                return
            self.resends += 1
        raise VehicleError(f"the vehicle did not make mission item {seq} current (MISSION_SET_CURRENT); its "
                           f"MISSION_CURRENT stays elsewhere")

    def _ensure_flying(self, plots: Sequence[int]) -> None:
        if not self._started or not self._armed:
            if self._started:
                log.warning("the vehicle is on the ground (disarmed): taking off again")
            self._take_off(plots)

    def follow_plan(self, plots: Sequence[int]) -> None:
        """The mission loop's new plan: upload it whole (in flight without a takeoff, started at
        its first plot), so the autopilot flies it smoothly; or as much of it as the autopilot
        stores (``max_items``), the rest window by window. During an upload that takes longer
        than flying a plot, the vehicle holds where it is."""
        plots = [int(p) for p in plots]
        if self._replan_t0 is not None:
            self._replan_wall_s = time.monotonic() - self._replan_t0
            self._replan_t0 = None
        if not plots:
            return
        self._plan = plots
        if not self._started or not self._armed:
            self._ensure_flying(plots)
            return
        if self._held is None or self._mode != self._held:
            self._check_mode(plots[0])  # never take the vehicle back from its pilot or its failsafe
        u = self._upload
        if u is not None:
            rest = u.plots[self._cursor:]
            if rest and rest == plots[:len(rest)] and (len(rest) == len(plots) or u.more):
                if self._held is not None:  # held for a re-plan that kept the plan: fly on
                    self._held = None
                    self._start_at(u, u.seqs[self._cursor])
                return
        self._replan(plots)

    def expect_replan(self) -> None:
        """The mission loop is about to re-plan. The vehicle would fly on along the old plan
        meanwhile, and back if the new one goes elsewhere; when the last re-plan took longer than
        :data:`REPLAN_HOLD_S` of the vehicle's time (a slow companion computer, a large field), the
        vehicle holds where it is (GUIDED, PX4's AUTO.LOITER) until the new plan starts."""
        self._replan_t0 = time.monotonic()
        if not (self._started and self._armed) or self._held is not None or self._upload is None:
            return
        if self._replan_wall_s * self._vehicle_rate() > REPLAN_HOLD_S and self._mode in _IN_MISSION:
            self._hold()
            self.replan_holds += 1

    def _hold(self) -> None:
        mode = "AUTO.LOITER" if self.autopilot is Autopilot.PX4 else "GUIDED"
        self._set_mode(mode)
        self._held = mode

    def _plan_from(self, plot: int) -> list[int]:
        """The plan from ``plot`` on; a plot outside the plan becomes the plan."""
        if plot not in self._plan:
            self._plan = [plot]
        return self._plan[self._plan.index(plot):]

    def _replan(self, plots: Sequence[int]) -> None:
        """Upload a plan in flight and start it at its first plot. An autopilot flies on along the
        old plan while a new one goes up (hundreds of metres for 500 items over a radio, and as
        many back), so for an upload longer than flying a plot the vehicle holds where it is
        (GUIDED, PX4's AUTO.LOITER) until the new plan starts."""
        if self._held is None and self._upload_s(self._items_of(len(plots))) > self.hold_s + 1.0:
            self._hold()
            self.upload_holds += 1
        held, self._held = self._held, None
        u = self._new_upload(plots, takeoff=False)
        if held is not None and self._mode != held:  # someone else moved the vehicle meanwhile
            self._check_mode(u.plots[0])
        self._start_at(u, u.seqs[0])

    def _items_of(self, n_plots: int) -> int:
        """About how many items an upload of a plan of ``n_plots`` holds: two a plot and a few
        more, as far as the autopilot stores them."""
        return min(2 * n_plots + 4, self.max_items or 1 << 30)

    def _vehicle_rate(self) -> float:
        """Vehicle seconds per wall second (1 on a real vehicle; more on a simulator run faster)."""
        if self._clock0 is not None:
            wall = time.monotonic() - self._clock0[0]
            if wall > 0.5:
                return max(1.0, (self._vehicle_ms - self._clock0[1]) / 1000.0 / wall)
        return 1.0

    def _upload_s(self, n_items: int) -> float:
        """Vehicle seconds an upload of ``n_items`` takes, at the rate of the longest upload so far."""
        return self._item_wall_s * n_items * self._vehicle_rate()

    def fly_to(self, plot: int) -> tuple[float, float]:
        """Fly to ``plot`` and hold there for its photo; return the measured ``(metres, joules)``.

        Raises
        ------
        BudgetExceededError
            The leg, the photo and the way home do not fit the budget, or the battery is low:
            the vehicle has been sent home.
        VehicleError
            The vehicle did not get there (timeout, left AUTO, passed the plot without holding).
        LinkLostError
        """
        plot = int(self.grid.check_plots(plot, "destination plot"))
        if not affordable(self.cost_model, self.grid, self._position, plot, self._launch, self.remaining_budget,
                          photos=1):
            self._go_home("budget")
            raise BudgetExceededError(f"flying to plot {plot} and photographing it would spend the return reserve; "
                                      "the vehicle is returning to launch")
        if (self._started and self.min_battery_pct is not None and self._battery is not None
                and self._battery < self.min_battery_pct):
            self._go_home("battery")
            raise BudgetExceededError(f"battery at {self._battery:.0f} % (below {self.min_battery_pct:.0f} %); "
                                      "the vehicle is returning to launch")
        if not self._started or not self._armed:
            self._ensure_flying(self._plan_from(plot))
        else:
            self._check_mode(plot)  # never take the vehicle back from its pilot or its failsafe
        u = self._upload
        assert u is not None
        rest = u.plots[self._cursor:]
        if plot in rest and not (u.more and plot == u.plots[-1] and len(self._plan_from(plot)) > 1):
            idx = self._cursor + rest.index(plot)
            if idx != self._cursor:  # the loop dropped the plots in between
                self._cursor = idx
                self._start_at(u, u.seqs[idx])
        else:  # a plot off the upload, or the last of a window: the plan from here goes up
            self._replan(self._plan_from(plot))
            u, idx = self._upload, 0
            assert u is not None
        before_d, before_e = self._distance, self._energy
        try:
            self._await(u, idx)
        except _Landed:  # the plan ran out (it ends with a return) while the loop was deciding
            log.warning("the vehicle landed before plot %d: taking off again", plot)
            self._take_off(self._plan_from(plot))
            u, idx = self._upload, 0
            assert u is not None
            self._await(u, idx)
        self._position = plot
        self._cursor = idx + 1
        if plot in self._plan:
            self._plan = self._plan[self._plan.index(plot) + 1:]
        return self._distance - before_d, self._energy - before_e

    def _hold_needed_ms(self, u: _Upload, idx: int) -> float:
        hold = float(u.items[u.seqs[idx]].param1)
        return 750.0 * hold  # three quarters of the hold: fixes come at a few Hz and some are lost

    def _await(self, u: _Upload, idx: int) -> None:
        """Wait until the vehicle has held over waypoint ``idx`` and the autopilot is done with it."""
        seq = u.seqs[idx]
        plot = u.plots[idx]
        need = self._hold_needed_ms(u, idx)
        t_wall = time.monotonic()
        t_vehicle = self._vehicle_ms
        leg = 0.0
        if self._fix is not None:
            leg = float(geodesic_m(self._fix[0], self._fix[1], *u.centres[idx]))
        limit_ms = 1000.0 * (leg / 0.5 + float(u.items[seq].param1) + 60.0)
        reflown = 0
        warned = False
        while True:
            d = u.dwell.get(idx)
            held = d is not None and d[4] is not None and d[2] >= need
            reached = seq in u.reached
            past = u.current > seq
            if held and (reached or past):
                assert d is not None  # held
                lat, lon, t_ms = d[4]
                self.arrivals.append(Arrival(plot, seq, lat, lon, t_ms, float(d[3]), d[2] / 1000.0,
                                             "reached" if reached else "current"))
                if not reached:
                    log.warning("MISSION_ITEM_REACHED for plot %d (item %d) was lost: confirmed from the position "
                                "and MISSION_CURRENT", plot, seq)
                self._await_camera(u, seq, plot)
                return
            if reached and not held and not warned:
                warned = True
                log.warning("MISSION_ITEM_REACHED for item %d came but the vehicle was not seen holding within "
                            "%.1f m of plot %d: not booked yet", seq, self.tolerance_m, plot)
            if past and not held:
                if reflown >= 3:
                    self._go_home("a plot passed without a hold")
                    raise VehicleError(f"the vehicle passed plot {plot} (mission item {seq}) without holding within "
                                       f"{self.tolerance_m:.1f} m of it, twice; it is returning to launch")
                reflown += 1
                log.warning("the vehicle passed plot %d without holding over it: flying it again", plot)
                u.dwell.pop(idx, None)
                u.reached.discard(seq)
                self._start_at(u, seq)
                continue
            self._check_mode(plot)
            if time.monotonic() - t_wall > self.arrive_timeout_s or self._vehicle_ms - t_vehicle > limit_ms:
                self._go_home("a plot not reached")
                raise VehicleError(f"the vehicle did not reach plot {plot} (mission item {seq}) in time "
                                   f"({(self._vehicle_ms - t_vehicle) / 1000:.0f} s vehicle time); it is returning "
                                   "to launch")
            self._pump(0.2)

    def _await_camera(self, u: _Upload, seq: int, plot: int) -> None:
        """When a camera item follows the waypoint, wait until the autopilot is past it: a command
        sent now (the next upload, the RTL at the end of the mission) must not pre-empt the shot."""
        camera = seq + 1
        if camera >= len(u.items) or u.items[camera].command not in _CAMERA_COMMANDS:
            return
        t_wall = time.monotonic()
        t_vehicle = self._vehicle_ms
        while u.current <= camera:
            if time.monotonic() - t_wall > self.timeout_s or self._vehicle_ms - t_vehicle > 5000.0:
                log.warning("the autopilot did not report moving past the camera item after plot %d (item %d); "
                            "going on", plot, camera)
                return
            self._pump(0.05)

    def _check_mode(self, plot: int) -> None:
        """The vehicle must still be flying the mission; say who took it away if not."""
        if self._pilot_override:
            raise VehicleError(f"the pilot has the vehicle (mode {self._mode}); fieldscout sends no more commands")
        u = self._upload
        planned_return = u is not None and u.current >= u.return_seq
        if not self._armed:
            if self._rel_alt < 1.0:
                raise _Landed(f"the vehicle landed on the way to plot {plot}")
            raise VehicleError(f"the vehicle disarmed in the air on the way to plot {plot}"
                               f"{self._texts_since(time.monotonic() - 10)}")
        if self._mode in _IN_MISSION or (planned_return and self._mode in _RETURNING):
            return
        if self._mode in _RETURNING:
            raise VehicleError(f"the autopilot switched to {self._mode} on the way to plot {plot} (a failsafe?)"
                               f"{self._texts_since(time.monotonic() - 10)}")
        self._pilot_override = True
        raise VehicleError(f"the vehicle left the mission for {self._mode} on the way to plot {plot}: the pilot has "
                           "it; fieldscout sends no more commands")

    def hover_for_observation(self) -> float:
        """Book the photo just taken (the hold was part of the waypoint, already flown): it is
        charged even if the measured flight left too little for it; the next leg then finds the
        budget spent and sends the vehicle home."""
        if not self.can_observe():
            log.warning("the photo at plot %d cut into the return reserve (the flight measured longer than "
                        "planned)", self._position)
        self._observations += 1
        joules = self.cost_model.energy_per_observation_j
        self._energy += joules
        return joules

    # ================================================================ return
    def _go_home(self, why: str) -> None:
        log.warning("sending the vehicle home: %s", why)
        self.return_to_launch()

    def return_to_launch(self) -> None:
        """Send the vehicle home and make sure it goes.

        MAV_CMD_NAV_RETURN_TO_LAUNCH until it is ACCEPTED and the HEARTBEAT shows a return or a
        landing (``retries`` times), then a mode change to RTL; raises
        :class:`~fieldscout.errors.AutopilotRefusedError` naming what the autopilot answered.
        """
        m = self._mav
        if not self._armed:
            return  # on the ground already
        answers: list[str] = []
        t0 = time.monotonic()
        for _ in range(self.retries + 1):
            try:
                self._command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH)
            except AutopilotRefusedError as exc:
                # refused because it is on the ground already? (the HEARTBEAT saying so may be late)
                if self._rel_alt < 0.5 and self._wait_until(lambda: not self._armed, 1.5):
                    return
                answers.append(str(exc).split(": ", 1)[-1])
                self.resends += 1
                continue
            if self._wait_until(lambda: self._mode in _RETURNING or not self._armed, self.timeout_s * 3):
                return
            answers.append(f"ACCEPTED but the vehicle stays in {self._mode}")
        try:
            self._set_mode("AUTO.RTL" if self.autopilot is Autopilot.PX4 else "RTL")
            return
        except VehicleError as exc:
            answers.append(f"mode change: {exc}")
        raise AutopilotRefusedError(f"the autopilot refused to return to launch: {'; '.join(answers[-3:])}"
                                    f"{self._texts_since(t0)}; take control and bring it home")

    def finish(self, wait_landed: bool = True) -> None:
        """End the flight: send the vehicle home (unless it is returning, landed, or the pilot
        has it) and wait for it to land and disarm (``land_timeout_s``)."""
        if self._closed or not self._started or self._pilot_override:
            return
        if self._armed and self._mode not in _RETURNING:
            self.return_to_launch()
        if wait_landed and not self._wait_until(lambda: not self._armed, self.land_timeout_s):
            log.warning("the vehicle has not landed and disarmed within %.0f s", self.land_timeout_s)

    def close(self) -> None:
        """Return the vehicle home (see :meth:`finish`) and release the link."""
        if self._closed:
            return
        try:
            self._recovering = True  # no link recovery inside the return: it is the last thing done
            if self._link_dead:  # one last short listen: the link may be back
                self._link_dead = not self._wait_until(lambda: time.monotonic() - self._last_heard < 0.5,
                                                       min(self.link_recover_s, 2.0))
            if not self._link_dead:
                self.finish()
        finally:
            self._closed = True
            self._stop_beat.set()
            self._beat.join(timeout=2)
            self.conn.close()

    def __enter__(self) -> MavlinkVehicle:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if kind is None:
            self.close()
            return
        try:  # an abort: still send the vehicle home, but do not hide why the mission stopped
            self.close()
        except FieldscoutError as err:
            log.error("after %s: %s", kind.__name__, err)
