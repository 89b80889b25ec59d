"""A live autopilot as a :class:`~fieldscout.mission.vehicle.Vehicle`, over MAVLink (pymavlink).

Each (re)plan is uploaded with the MAVLink mission protocol (MISSION_COUNT, then one
MISSION_ITEM_INT per MISSION_REQUEST_INT, closed by MISSION_ACK), with timeouts and resends,
and started with MAV_CMD_MISSION_START. The vehicle then reports MISSION_ITEM_REACHED as it
reaches each waypoint (where it holds for the photo) and GLOBAL_POSITION_INT as it flies; the
flown distance is measured from those positions. If the budget reserve would be crossed, the
vehicle is sent home (MAV_CMD_NAV_RETURN_TO_LAUNCH) and :class:`BudgetExceededError` raised; if
the link is silent for ``link_timeout_s``, :class:`LinkLostError` is raised (the journal keeps
everything observed so far, for ``--resume``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from ..costs import CostModel, affordable
from ..errors import BudgetExceededError, LinkLostError, VehicleError
from ..geo.field import GeoField
from .vehicle import VehicleAccounts

__all__ = ["LinkLostError", "MavlinkVehicle"]

EARTH_RADIUS_M = 6_371_000.0


def _metres(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Ground distance between two WGS84 points (haversine)."""
    p1, p2 = math.radians(lat1), math.radians(lat2)
    dp, dl = p2 - p1, math.radians(lon2 - lon1)
    a = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * math.asin(min(1.0, math.sqrt(a)))


class MavlinkVehicle(VehicleAccounts):
    """Fly a real (or emulated) MAVLink autopilot plot by plot.

    Parameters
    ----------
    connection : str
        pymavlink connection string, e.g. ``"udpin:0.0.0.0:14550"`` or ``"/dev/ttyACM0"``.
    field : GeoField
        The field's grid and georeference (plot index <-> lat/lon).
    cost_model, budget, launch
        As for the simulator: the budget in the cost model's unit, the launch plot (home).
    altitude_m, hold_s : float
        Flight altitude above home and hold time for each photo.
    timeout_s : float
        Wait for each mission-protocol reply before resending.
    retries : int
        Resends per message before giving up.
    link_timeout_s : float
        Silence after which the link counts as lost.
    arrive_timeout_s : float
        Longest wait for one waypoint.
    """

    def __init__(self, connection: str, field: GeoField, cost_model: CostModel, budget: float, launch: int, *,
                 altitude_m: float = 20.0, hold_s: float = 4.0, timeout_s: float = 1.0, retries: int = 5,
                 link_timeout_s: float = 5.0, arrive_timeout_s: float = 600.0, target_system: int = 1,
                 target_component: int = 1):
        from pymavlink import mavutil

        super().__init__(field.grid, cost_model, budget, launch)
        self.field = field
        self.altitude_m = altitude_m
        self.hold_s = hold_s
        self.timeout_s = timeout_s
        self.retries = retries
        self.link_timeout_s = link_timeout_s
        self.arrive_timeout_s = arrive_timeout_s
        self.target = (target_system, target_component)
        self._plan: list[int] = []
        self._last_fix: tuple[float, float] | None = None
        self._last_heard = time.monotonic()
        self.uploads = 0
        self.resends = 0
        self.conn = mavutil.mavlink_connection(connection, source_system=255, source_component=190)
        self._mavlink = mavutil.mavlink
        self._wait(["HEARTBEAT"], self.link_timeout_s)

    # ------------------------------------------------------------ messaging
    def _wait(self, types: Sequence[str], timeout: float):
        """The next message of one of ``types`` within ``timeout``, or None; tracks positions
        and link liveness meanwhile."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            now = time.monotonic()
            if msg is None:
                if now - self._last_heard > self.link_timeout_s:
                    raise LinkLostError(f"no MAVLink message from the vehicle for {self.link_timeout_s:.1f} s")
                continue
            self._last_heard = now
            kind = msg.get_type()
            if kind == "GLOBAL_POSITION_INT":
                self._track(msg.lat / 1e7, msg.lon / 1e7)
            if kind in types:
                return msg

    def _track(self, lat: float, lon: float) -> None:
        if self._last_fix is not None:
            metres = _metres(*self._last_fix, lat, lon)
            self._distance += metres
            self._energy += self.cost_model.energy_per_m_j * metres
        self._last_fix = (lat, lon)

    def _items(self, plots: Sequence[int]) -> list[tuple[int, int, float, float, float, float]]:
        """(command, frame, hold, lat, lon, alt) of home then each plot."""
        pts = self.field.centres_lonlat(np.asarray([self._launch, *plots], dtype=np.int64))
        rel = self._mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        wp = self._mavlink.MAV_CMD_NAV_WAYPOINT
        items = [(wp, self._mavlink.MAV_FRAME_GLOBAL_INT, 0.0, pts[0, 1], pts[0, 0], 0.0)]
        items += [(wp, rel, self.hold_s, lat, lon, self.altitude_m) for lon, lat in pts[1:]]
        return items

    def upload(self, plots: Sequence[int]) -> None:
        """Upload a mission visiting ``plots`` (item 0 is home) and start it."""
        items = self._items(plots)
        m = self._mavlink
        for _attempt in range(self.retries + 1):
            self.conn.mav.mission_count_send(*self.target, len(items), m.MAV_MISSION_TYPE_MISSION)
            if self._serve_requests(items):
                break
            self.resends += 1
        else:
            raise LinkLostError(f"the vehicle did not accept the mission after {self.retries + 1} attempts")
        self.uploads += 1
        self._plan = list(plots)
        self._command(m.MAV_CMD_MISSION_START, 1, len(items) - 1)

    def _serve_requests(self, items) -> bool:
        m = self._mavlink
        while True:
            msg = self._wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], self.timeout_s)
            if msg is None:
                return False  # no reply: the caller resends MISSION_COUNT
            if msg.get_type() == "MISSION_ACK":
                if msg.type != m.MAV_MISSION_ACCEPTED:
                    raise VehicleError(f"the vehicle rejected the mission (MAV_MISSION_RESULT {msg.type})")
                return True
            seq = msg.seq
            if not 0 <= seq < len(items):
                continue
            cmd, frame, hold, lat, lon, alt = items[seq]
            self.conn.mav.mission_item_int_send(*self.target, seq, frame, cmd, 0, 1, hold, 0.5, 0, float("nan"),
                                                round(lat * 1e7), round(lon * 1e7), alt,
                                                m.MAV_MISSION_TYPE_MISSION)

    def _command(self, command: int, p1: float = 0, p2: float = 0) -> None:
        for _ in range(self.retries + 1):
            self.conn.mav.command_long_send(*self.target, command, 0, p1, p2, 0, 0, 0, 0, 0)
            ack = self._wait(["COMMAND_ACK"], self.timeout_s)
            if ack is not None and ack.command == command:
                return
            self.resends += 1
        raise LinkLostError(f"no COMMAND_ACK for MAV_CMD {command}")

    # --------------------------------------------------------------- flight
    def follow_plan(self, plots: Sequence[int]) -> None:
        """The mission loop's new plan: upload it whole, so the autopilot flies it smoothly."""
        if list(plots) != self._plan:
            self.upload(list(plots))

    def fly_to(self, plot: int) -> tuple[float, float]:
        plot = int(plot)
        if not affordable(self.cost_model, self.grid, self._position, plot, self._launch, self.remaining_budget,
                          photos=1):
            self.return_to_launch()
            raise BudgetExceededError(f"flying to plot {plot} would spend the return reserve; returning to launch")
        if plot not in self._plan:
            self.upload([plot])
        seq = self._plan.index(plot) + 1
        before_d, before_e = self._distance, self._energy
        deadline = time.monotonic() + self.arrive_timeout_s
        while True:
            msg = self._wait(["MISSION_ITEM_REACHED"], max(deadline - time.monotonic(), 0.0))
            if msg is None:
                raise LinkLostError(f"the vehicle did not reach plot {plot} within {self.arrive_timeout_s:.0f} s")
            if msg.seq == seq:
                break
        self._position = plot
        return self._distance - before_d, self._energy - before_e

    def hover_for_observation(self) -> float:
        return self._charge_observation()  # the hold itself is part of the uploaded waypoint

    def return_to_launch(self) -> None:
        """Send the vehicle home."""
        self._command(self._mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)

    def close(self) -> None:
        self.conn.close()
