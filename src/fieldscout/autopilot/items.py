"""MAVLink mission, geofence and rally items for a survey, built the way each autopilot accepts them.

Pure functions of plain WGS84 coordinates: no files, no link. The same items feed the
QGroundControl ``.plan`` and ``QGC WPL 110`` writers (:mod:`fieldscout.geo.export`) and the live
upload (one ``MISSION_ITEM_INT`` per item, :meth:`MissionItem.mission_item_int_args`).

The mission, per personality (``H`` home, ``T`` takeoff, ``W`` survey waypoint, ``C`` camera
trigger, ``R`` return):

* ``ardupilot-copter``: ``H T (W C)* R``. ArduPilot keeps home at sequence 0
  (``AP_MISSION_FIRST_REAL_COMMAND 1 // command #0 reserved to hold home position``, AP_Mission.h)
  and overwrites it with the vehicle's own home when it arms; the item is still sent so that the
  numbering matches. ``ModeAuto::init`` refuses AUTO from the ground with "Auto: Missing Takeoff
  Cmd" unless ``AP_Mission::starts_with_takeoff_cmd()`` finds a NAV_TAKEOFF from sequence 1, hence
  ``T`` right after ``H``. The observation is a hold (NAV_WAYPOINT param1; ArduCopter stores it as
  whole seconds, so it is rounded *up*) followed by MAV_CMD_DO_DIGICAM_CONTROL (shoot = param5 =
  1). ArduPilot starts the DO items that follow a NAV item when the *next* NAV item is loaded, that
  is the moment the hold ends: the camera fires after it has settled, still over the plot. DIGICAM
  is used rather than MAV_CMD_IMAGE_START_CAPTURE because every ArduPilot version executes it in
  missions, while IMAGE_START_CAPTURE needs 4.4 or later (ArduPilot dev docs, "Control a Camera";
  wiki "Mission Commands", Copter and Plane lists).
* ``ardupilot-plane``: ``H T (W C)* R`` with NAV_TAKEOFF param1 the minimum climb pitch (wiki:
  "Pitch/climb angle in degrees") and no hold (a plane cannot hover; ArduPlane ignores
  NAV_WAYPOINT param1). DIGICAM fires as the plane reaches the waypoint's acceptance radius.
  Landing a plane needs an approach (DO_LAND_START ...), so only ``return_mode="rtl"``.
* ``px4``: ``T (W C)* R``, no home item (QGroundControl's PX4 plugin,
  ``sendHomePositionToVehicle() == false``, uploads from the first real item). The hold is
  NAV_WAYPOINT param1 in decimal seconds and yaw param4 = NaN ("use the current system yaw heading
  mode"); the trigger is MAV_CMD_IMAGE_START_CAPTURE with param3 = 1 (one image), which PX4's
  navigator runs after the waypoint (and its hold) completes, turns into DIGICAM_CONTROL for a
  camera wired to the flight controller and forwards to MAVLink cameras
  (``Navigator::publish_vehicle_cmd``; PX4 docs "Cameras Connected to Flight Controller Outputs").

Positions use MAV_FRAME_GLOBAL_RELATIVE_ALT (altitude above home), or its ``_INT`` twin with
``int_frames=True``; home is MAV_FRAME_GLOBAL with its altitude above mean sea level; items without
a position (RTL, camera) use MAV_FRAME_MISSION, as QGroundControl writes them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pymavlink.dialects.v20 import common as mavlink

from ..errors import InputError
from .personality import Autopilot, resolve_autopilot

__all__ = [
    "CAMERA_ACTIONS",
    "RETURN_MODES",
    "MissionItem",
    "build_mission",
    "fence_items",
    "home_item",
    "rally_items",
    "renumber",
    "survey_seqs",
]

CameraAction = Literal["auto", "digicam", "image-capture", "none"]
ReturnMode = Literal["rtl", "land"]
#: ``camera=`` values: the personality's default trigger, one named trigger, or a hold only.
CAMERA_ACTIONS: tuple[str, ...] = ("auto", "digicam", "image-capture", "none")
#: ``return_mode=`` values: MAV_CMD_NAV_RETURN_TO_LAUNCH, or fly over home and MAV_CMD_NAV_LAND.
RETURN_MODES: tuple[str, ...] = ("rtl", "land")

_GLOBAL_FRAMES = frozenset({mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                            mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                            mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
#: ArduCopter keeps NAV_WAYPOINT's hold in a 16-bit count of seconds.
_MAX_HOLD_S = 65535


@dataclass(frozen=True)
class MissionItem:
    """One MAVLink mission item, as ``MISSION_ITEM_INT`` carries it.

    Attributes
    ----------
    seq : int
        Sequence number within its ``mission_type`` (from 0).
    frame, command : int
        ``MAV_FRAME`` and ``MAV_CMD``.
    current, autocontinue : int
        0 or 1.
    param1, param2, param3, param4 : float
        Command parameters 1-4 (NaN where MAVLink says "NaN for default").
    x, y, z : float
        Parameters 5-7: latitude and longitude in degrees and altitude in metres for global
        frames (scaled by 1e7 only on the wire, see :attr:`x_int`), plain numbers otherwise.
    mission_type : int
        ``MAV_MISSION_TYPE``: 0 mission, 1 fence, 2 rally.
    role : str
        What the item is for in a fieldscout survey: ``"home"``, ``"takeoff"``, ``"survey"``,
        ``"camera"``, ``"return"``, ``"land"``, ``"fence"`` or ``"rally"``. Not sent; not compared.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION
    role: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if self.seq < 0 or self.current not in (0, 1) or self.autocontinue not in (0, 1):
            raise InputError(f"mission item: seq must be >= 0 and current, autocontinue 0 or 1; got seq={self.seq}, "
                             f"current={self.current}, autocontinue={self.autocontinue}")

    @property
    def is_global(self) -> bool:
        """True if x, y are a latitude and longitude."""
        return self.frame in _GLOBAL_FRAMES

    @property
    def params(self) -> tuple[float, float, float, float, float, float, float]:
        """param1..param4, x, y, z: the seven values of ``MISSION_ITEM`` or a QGC ``params`` list."""
        return (self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z)

    @property
    def x_int(self) -> int:
        """``MISSION_ITEM_INT.x``: latitude * 1e7 in global frames, else param5 as an integer."""
        return round(self.x * 1e7) if self.is_global else round(self.x)

    @property
    def y_int(self) -> int:
        """``MISSION_ITEM_INT.y``: longitude * 1e7 in global frames, else param6 as an integer."""
        return round(self.y * 1e7) if self.is_global else round(self.y)

    def mission_item_int_args(self, target_system: int, target_component: int) -> tuple:
        """Arguments of pymavlink's ``mav.mission_item_int_send`` for this item, in order."""
        return (target_system, target_component, self.seq, self.frame, self.command, self.current,
                self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x_int, self.y_int,
                self.z, self.mission_type)


# ---------------------------------------------------------------------------------------- checks
def _finite(name: str, value: float, low: float | None = None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (low is not None and v < low):
        bound = "" if low is None else f" and at least {low:g}"
        raise InputError(f"{name} must be finite{bound}, got {value!r}")
    return v


def _latlon(lat: ArrayLike, lon: ArrayLike, what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    try:
        la = np.atleast_1d(np.asarray(lat, dtype=np.float64))
        lo = np.atleast_1d(np.asarray(lon, dtype=np.float64))
    except (TypeError, ValueError):
        raise InputError(f"{what}: latitudes and longitudes must be numbers") from None
    if la.ndim != 1 or la.shape != lo.shape:
        raise InputError(f"{what}: expected two 1-D arrays of equal length, got shapes {la.shape} and {lo.shape}")
    bad = ~(np.isfinite(la) & np.isfinite(lo) & (np.abs(la) <= 90) & (np.abs(lo) <= 180))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{what}: point {i} (lat {la[i]}, lon {lo[i]}) is not a WGS84 position")
    return la, lo


def _frames(int_frames: bool) -> tuple[int, int]:
    """(absolute, relative-to-home) global frames."""
    if int_frames:
        return mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT


# ------------------------------------------------------------------------------------- builders
def home_item(lat: float, lon: float, alt_amsl_m: float, *, seq: int = 0, int_frames: bool = False) -> MissionItem:
    """The ArduPilot / ``QGC WPL 110`` home item: NAV_WAYPOINT in MAV_FRAME_GLOBAL at the home
    position, altitude above mean sea level, ``current = 1``."""
    la, lo = _latlon([lat], [lon], "home")
    alt = _finite("home altitude (m AMSL)", alt_amsl_m)
    absolute, _ = _frames(int_frames)
    return MissionItem(seq, absolute, mavlink.MAV_CMD_NAV_WAYPOINT, current=1, x=float(la[0]), y=float(lo[0]),
                       z=alt, role="home")


def build_mission(lat: ArrayLike, lon: ArrayLike, *, home: tuple[float, float, float],
                  autopilot: str | Autopilot, altitude_m: float = 20.0, hold_s: float = 4.0,
                  camera: CameraAction = "auto", return_mode: ReturnMode = "rtl",
                  takeoff_pitch_deg: float = 15.0, takeoff: bool = True,
                  int_frames: bool = False, linger_s: float = 0.0) -> list[MissionItem]:
    """The survey as mission items (``mission_type`` MISSION) for one autopilot.

    Parameters
    ----------
    lat, lon : array_like of float, shape (n,)
        WGS84 degrees of the survey points, in flight order.
    home : (float, float, float)
        Launch position: latitude, longitude (degrees) and altitude above mean sea level (m).
    autopilot : str or Autopilot
        ``"ardupilot-copter"``, ``"ardupilot-plane"`` or ``"px4"`` (from a live vehicle:
        :func:`~fieldscout.autopilot.autopilot_from_heartbeat`).
    altitude_m : float
        Survey and takeoff altitude above home.
    hold_s : float
        Hold at each survey point so that the camera settles (rotary wing only; ArduCopter rounds
        it up to whole seconds).
    camera : {"auto", "digicam", "image-capture", "none"}
        Trigger after each hold: the personality's own (DIGICAM_CONTROL for ArduPilot,
        IMAGE_START_CAPTURE for PX4), one of them by name, or none (hold only, e.g. when the
        ground station takes the picture itself on MISSION_ITEM_REACHED).
    return_mode : {"rtl", "land"}
        MAV_CMD_NAV_RETURN_TO_LAUNCH, or a waypoint over home then MAV_CMD_NAV_LAND there.
    takeoff_pitch_deg : float
        ArduPlane's NAV_TAKEOFF param1, the minimum climb pitch.
    takeoff : bool
        Include the takeoff. Leave it out only for a mission uploaded in flight (a replan):
        ArduCopter skips a takeoff it is already above, but PX4 flies an airborne takeoff item as
        a waypoint at the takeoff position, i.e. back over home.
    int_frames : bool
        Use the ``_INT`` frames (MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT).
    linger_s : float
        Loiter this long over the last survey point before the return (MAV_CMD_NAV_LOITER_TIME,
        param1 seconds; ``role="linger"``; rotary wing only). A live ground station that uploads
        each plan as it is made uses it so that the vehicle waits for the next plan instead of
        heading home while it is being computed; the return stays the end of every plan, so a
        vehicle that loses its ground station still comes home. Default 0: none (mission files).

    Returns
    -------
    list of MissionItem
        Numbered from 0; the survey waypoints carry ``role="survey"`` (see :func:`survey_seqs`).

    Raises
    ------
    InputError
        A bad position, altitude or hold, an unknown option, or ``return_mode="land"`` for a plane.

    Examples
    --------
    >>> items = build_mission([43.6], [1.45], home=(43.6001, 1.4501, 152.0), autopilot="px4")
    >>> [it.role for it in items]
    ['takeoff', 'survey', 'camera', 'return']
    >>> [it.role for it in build_mission([43.6], [1.45], home=(43.6001, 1.4501, 152.0),
    ...                                  autopilot="ardupilot-copter", camera="none")]
    ['home', 'takeoff', 'survey', 'return']
    """
    ap = resolve_autopilot(autopilot)
    la, lo = _latlon(lat, lon, "survey points")
    if not (isinstance(home, Sequence) and len(home) == 3):
        raise InputError(f"home must be (lat, lon, altitude m AMSL), got {home!r}")
    hla, hlo = (float(v[0]) for v in _latlon([home[0]], [home[1]], "home"))
    halt = _finite("home altitude (m AMSL)", home[2])
    altitude_m = _finite("altitude_m", altitude_m)
    if altitude_m <= 0:
        raise InputError(f"altitude_m must be above home (> 0), got {altitude_m!r}")
    hold_s = _finite("hold_s", hold_s, low=0.0)
    linger_s = _finite("linger_s", linger_s, low=0.0)
    pitch = _finite("takeoff_pitch_deg", takeoff_pitch_deg, low=0.0)
    if camera not in CAMERA_ACTIONS:
        raise InputError(f"unknown camera action {camera!r}; use one of {', '.join(CAMERA_ACTIONS)}")
    if return_mode not in RETURN_MODES:
        raise InputError(f"unknown return mode {return_mode!r}; use one of {', '.join(RETURN_MODES)}")
    if return_mode == "land" and ap is Autopilot.ARDUPILOT_PLANE:
        raise InputError("return_mode='land' needs a landing approach on a plane; use 'rtl'")

    px4 = ap is Autopilot.PX4
    _, rel = _frames(int_frames)
    yaw = math.nan if px4 else 0.0  # PX4: NaN keeps its yaw mode; ArduPilot ignores param4 here
    if not ap.hovers:
        hold = 0.0
    elif px4:
        hold = hold_s
    else:  # ArduCopter truncates to whole seconds: round up so the camera gets the settle asked for
        hold = float(min(math.ceil(hold_s - 1e-9), _MAX_HOLD_S))
    trigger = {"auto": "image-capture" if px4 else "digicam"}.get(camera, camera)

    out: list[MissionItem] = []
    if ap.home_at_seq0:
        out.append(home_item(hla, hlo, halt, int_frames=int_frames))
    if takeoff:
        out.append(MissionItem(0, rel, mavlink.MAV_CMD_NAV_TAKEOFF,
                               param1=pitch if ap is Autopilot.ARDUPILOT_PLANE else 0.0, param4=yaw,
                               x=hla, y=hlo, z=altitude_m, role="takeoff"))
    for k, (a, o) in enumerate(zip(la.tolist(), lo.tolist(), strict=True)):
        out.append(MissionItem(0, rel, mavlink.MAV_CMD_NAV_WAYPOINT, param1=hold, param4=yaw, x=a, y=o,
                               z=altitude_m, role="survey"))
        if trigger == "digicam":  # param5 (x) = 1: shoot
            out.append(MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_DIGICAM_CONTROL, x=1.0,
                                   role="camera"))
        elif trigger == "image-capture":  # all cameras, no interval, one image, capture number k + 1
            out.append(MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_IMAGE_START_CAPTURE,
                                   param3=1.0, param4=float(k + 1), role="camera"))
    if linger_s > 0 and ap.hovers and len(la):
        out.append(MissionItem(0, rel, mavlink.MAV_CMD_NAV_LOITER_TIME, param1=linger_s, x=float(la[-1]),
                               y=float(lo[-1]), z=altitude_m, role="linger"))
    if return_mode == "rtl":
        out.append(MissionItem(0, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, role="return"))
    else:
        out.append(MissionItem(0, rel, mavlink.MAV_CMD_NAV_WAYPOINT, param4=yaw, x=hla, y=hlo, z=altitude_m,
                               role="return"))
        out.append(MissionItem(0, rel, mavlink.MAV_CMD_NAV_LAND, param4=yaw, x=hla, y=hlo, z=0.0, role="land"))
    return renumber(out)


def renumber(items: Sequence[MissionItem], start: int = 0, *, current_first: bool = True) -> list[MissionItem]:
    """The items with ``seq`` counted from ``start``; ``current = 1`` on the first only (or on
    none, for a fence or rally list, where "current" means nothing)."""
    return [replace(it, seq=start + i, current=int(current_first and i == 0)) for i, it in enumerate(items)]


def survey_seqs(items: Sequence[MissionItem]) -> list[int]:
    """Sequence numbers of the survey waypoints, in flight order: what MISSION_ITEM_REACHED
    reports on arriving over each survey point."""
    return [it.seq for it in items if it.role == "survey"]


def _clockwise(la: NDArray, lo: NDArray) -> tuple[NDArray, NDArray]:
    # shoelace with x = lon, y = lat: positive = counter-clockwise (scaling lon by cos(lat) does
    # not change the sign)
    area = float(np.dot(lo, np.roll(la, -1)) - np.dot(la, np.roll(lo, -1)))
    return (la[::-1], lo[::-1]) if area > 0 else (la, lo)


def fence_items(polygons: Sequence[tuple[ArrayLike, ArrayLike]], *, exclusion: Sequence[bool] | None = None,
                int_frames: bool = False) -> list[MissionItem]:
    """Geofence polygons as ``mission_type`` FENCE items.

    Parameters
    ----------
    polygons : sequence of (lat, lon) array pairs
        One ring per polygon, open or closed (a repeated first vertex is dropped), at least three
        vertices. Vertices are written clockwise, the winding QGroundControl's plan format asks for.
    exclusion : sequence of bool, optional
        True for an exclusion polygon (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION); default all
        inclusion (MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, one group: the vehicle must stay
        inside all of them).
    int_frames : bool
        MAV_FRAME_GLOBAL_INT instead of MAV_FRAME_GLOBAL.

    Returns
    -------
    list of MissionItem
        One per vertex, param1 = the polygon's vertex count, numbered from 0 (a fence has no home).
    """
    excl = [False] * len(polygons) if exclusion is None else [bool(e) for e in exclusion]
    if len(excl) != len(polygons):
        raise InputError(f"fence: {len(polygons)} polygons but {len(excl)} exclusion flags")
    absolute, _ = _frames(int_frames)
    out: list[MissionItem] = []
    for i, ((lat, lon), ex) in enumerate(zip(polygons, excl, strict=True)):
        la, lo = _latlon(lat, lon, f"fence polygon {i}")
        if len(la) > 1 and la[0] == la[-1] and lo[0] == lo[-1]:
            la, lo = la[:-1], lo[:-1]
        if len(la) < 3:
            raise InputError(f"fence polygon {i}: needs at least 3 vertices, got {len(la)}")
        la, lo = _clockwise(la, lo)
        cmd = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION if ex
               else mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION)
        out += [MissionItem(0, absolute, cmd, param1=float(len(la)), x=a, y=o,
                            mission_type=mavlink.MAV_MISSION_TYPE_FENCE, role="fence")
                for a, o in zip(la.tolist(), lo.tolist(), strict=True)]
    return renumber(out, current_first=False)


def rally_items(lat: ArrayLike, lon: ArrayLike, *, altitude_m: float, int_frames: bool = False) -> list[MissionItem]:
    """Rally points as ``mission_type`` RALLY items (MAV_CMD_NAV_RALLY_POINT), altitude above
    home (ArduPilot flies there at that altitude; PX4 reads it as the ground altitude, see
    QGroundControl's plan-format doc)."""
    la, lo = _latlon(lat, lon, "rally points")
    alt = _finite("rally altitude_m", altitude_m)
    _, rel = _frames(int_frames)
    return renumber([MissionItem(0, rel, mavlink.MAV_CMD_NAV_RALLY_POINT, x=a, y=o, z=alt,
                                 mission_type=mavlink.MAV_MISSION_TYPE_RALLY, role="rally")
                     for a, o in zip(la.tolist(), lo.tolist(), strict=True)], current_first=False)
