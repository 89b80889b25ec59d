"""Opening a MAVLink 2 link with pymavlink.

:func:`pymavlink.mavutil.mavlink_connection` speaks MAVLink 1 until it *receives* a MAVLink 2
packet (``mavfile.auto_mavlink_version``), unless the process sets ``MAVLINK20`` before pymavlink
is imported. MAVLink 1 has no ``mission_type`` field, so geofence and rally uploads cannot be
expressed in it (ArduPilot answers them with "Need mavlink2 for item transfer",
``MissionItemProtocol::mavlink2_requirement_met``). :func:`mavlink2_connection` opens the link
and switches that one connection to MAVLink 2 at once, as pymavlink's own auto-switch does,
without touching the process environment.
"""

from __future__ import annotations

import os
from typing import Any

from ..errors import InputError

__all__ = ["mavlink2_connection"]


def mavlink2_connection(address: str, *, source_system: int, source_component: int) -> Any:
    """A pymavlink connection to ``address`` that sends and parses MAVLink 2.

    Parameters
    ----------
    address : str
        Any pymavlink connection string (``udpin:127.0.0.1:14550``, ``udpout:...``,
        ``tcp:HOST:PORT``, a serial device).
    source_system, source_component : int
        Our own system and component ids.

    Returns
    -------
    pymavlink.mavutil.mavfile
    """
    from pymavlink import mavutil
    from pymavlink.dialects.v20 import ardupilotmega as v2

    def refuse(reason: str) -> InputError:
        return InputError(f"cannot open the MAVLink link {address!r}: {reason} (expected e.g. udpin:0.0.0.0:14550, "
                          "udpout:HOST:PORT, tcp:HOST:PORT or a serial device)")

    if not address.strip():
        raise refuse("empty")
    if os.path.isfile(address) or os.path.isdir(address):  # pymavlink would read a file as a log, forever
        raise refuse("a file or folder, not a serial device")
    try:
        conn = mavutil.mavlink_connection(address, source_system=source_system, source_component=source_component)
    except (ValueError, OSError, OverflowError) as exc:  # pymavlink parses the address as it opens it
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise refuse(reason) from None
    except ImportError:  # a serial device, without pyserial installed
        raise refuse("serial links need pyserial (pip install pyserial)") from None
    if conn.WIRE_PROTOCOL_VERSION != "2.0":
        old = conn.mav
        conn.mav = v2.MAVLink(conn, srcSystem=source_system, srcComponent=source_component)
        conn.mav.robust_parsing = True
        if old.callback is not None:
            conn.mav.set_callback(old.callback, *(old.callback_args or ()), **(old.callback_kwargs or {}))
        conn.WIRE_PROTOCOL_VERSION = "2.0"
    conn.first_byte = False  # already MAVLink 2: no switching on the first packet
    return conn
