"""Which autopilot a mission is written for, and what that changes.

Three personalities are supported. Each fixes the ``MAV_AUTOPILOT`` / ``MAV_TYPE`` pair that a
ground station expects (QGroundControl's ``firmwareType`` / ``vehicleType``), whether MAVLink
mission sequence 0 is the home position, and the camera command that the autopilot executes in a
mission:

=====================  ============  ==========  ===========  =============================
personality            MAV_AUTOPILOT MAV_TYPE    seq 0 home   camera trigger in a mission
=====================  ============  ==========  ===========  =============================
``ardupilot-copter``   3 (APM)       2 (quad)    yes          MAV_CMD_DO_DIGICAM_CONTROL
``ardupilot-plane``    3 (APM)       1 (plane)   yes          MAV_CMD_DO_DIGICAM_CONTROL
``px4``                12 (PX4)      2 (quad)    no           MAV_CMD_IMAGE_START_CAPTURE
=====================  ============  ==========  ===========  =============================

Sources: ArduPilot's ``AP_Mission.h`` (``AP_MISSION_FIRST_REAL_COMMAND 1 // command #0 reserved
to hold home position``); QGroundControl's ``FirmwarePlugin::sendHomePositionToVehicle`` (true
for the APM plugin, false for PX4: ``PlanManager::writeMissionItems`` drops item 0 for PX4).
"""

from __future__ import annotations

import enum

from ..errors import InputError

__all__ = ["AUTOPILOTS", "Autopilot", "autopilot_from_heartbeat", "resolve_autopilot"]

# MAV_AUTOPILOT and MAV_TYPE values (MAVLink common.xml), spelt out so this module stays free of
# a dialect import.
_MAV_AUTOPILOT_ARDUPILOTMEGA = 3
_MAV_AUTOPILOT_PX4 = 12
_MAV_TYPE_FIXED_WING = 1
_MAV_TYPE_QUADROTOR = 2
#: Rotary-wing MAV_TYPEs that ArduCopter and PX4's multicopter build report in HEARTBEAT.type:
#: quad, coaxial, helicopter, hexa, octo, tri, dodeca.
_ROTARY = frozenset({2, 3, 4, 13, 14, 15, 29})


class Autopilot(enum.StrEnum):
    """An autopilot personality: the firmware and airframe a mission is built for."""

    ARDUPILOT_COPTER = "ardupilot-copter"
    ARDUPILOT_PLANE = "ardupilot-plane"
    PX4 = "px4"

    @property
    def mav_autopilot(self) -> int:
        """``MAV_AUTOPILOT`` value (QGC ``firmwareType``)."""
        return _MAV_AUTOPILOT_PX4 if self is Autopilot.PX4 else _MAV_AUTOPILOT_ARDUPILOTMEGA

    @property
    def mav_type(self) -> int:
        """``MAV_TYPE`` value (QGC ``vehicleType``)."""
        return _MAV_TYPE_FIXED_WING if self is Autopilot.ARDUPILOT_PLANE else _MAV_TYPE_QUADROTOR

    @property
    def home_at_seq0(self) -> bool:
        """True where mission sequence 0 holds home (ArduPilot), False where it is the first
        real item (PX4)."""
        return self is not Autopilot.PX4

    @property
    def hovers(self) -> bool:
        """Whether the vehicle can hold still over a waypoint (a plane cannot: ArduPlane ignores
        NAV_WAYPOINT's hold time)."""
        return self is not Autopilot.ARDUPILOT_PLANE


#: The personality names, e.g. for a command-line ``choices=``.
AUTOPILOTS: tuple[str, ...] = tuple(a.value for a in Autopilot)


def resolve_autopilot(autopilot: str | Autopilot) -> Autopilot:
    """The :class:`Autopilot` named ``autopilot`` (``"ardupilot-copter"``, ``"ardupilot-plane"``
    or ``"px4"``).

    Raises
    ------
    InputError
        For any other name.
    """
    if isinstance(autopilot, Autopilot):
        return autopilot
    try:
        return Autopilot(str(autopilot).strip().lower())
    except ValueError:
        raise InputError(f"unknown autopilot {autopilot!r}; use one of {', '.join(AUTOPILOTS)}") from None


def autopilot_from_heartbeat(autopilot: int, mav_type: int) -> Autopilot:
    """The personality of a live vehicle from its ``HEARTBEAT.autopilot`` and ``HEARTBEAT.type``.

    Parameters
    ----------
    autopilot : int
        ``MAV_AUTOPILOT`` (3 ArduPilot, 12 PX4).
    mav_type : int
        ``MAV_TYPE`` (1 fixed wing; 2, 3, 4, 13, 14, 15, 29 rotary wing).

    Raises
    ------
    InputError
        For a firmware or airframe without a personality here (a VTOL, a rover, PX4 fixed wing).

    Examples
    --------
    >>> autopilot_from_heartbeat(3, 2).value
    'ardupilot-copter'
    >>> autopilot_from_heartbeat(12, 13).value
    'px4'
    """
    autopilot, mav_type = int(autopilot), int(mav_type)
    if autopilot == _MAV_AUTOPILOT_ARDUPILOTMEGA:
        if mav_type in _ROTARY:
            return Autopilot.ARDUPILOT_COPTER
        if mav_type == _MAV_TYPE_FIXED_WING:
            return Autopilot.ARDUPILOT_PLANE
    elif autopilot == _MAV_AUTOPILOT_PX4 and mav_type in _ROTARY:
        return Autopilot.PX4
    raise InputError(f"no mission personality for MAV_AUTOPILOT {autopilot} with MAV_TYPE {mav_type}; "
                     f"supported: ArduPilot copter or plane, PX4 multicopter")
