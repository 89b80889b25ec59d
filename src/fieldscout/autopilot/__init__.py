"""Autopilot-aware MAVLink items: the one builder of mission, geofence and rally items, used by the
file exporters (:mod:`fieldscout.geo.export`) and the live MAVLink vehicle.

Pure: plain WGS84 coordinates in, small frozen :class:`MissionItem` records out; no files, no link.
"""

from .items import (
    CAMERA_ACTIONS,
    RETURN_MODES,
    MissionItem,
    build_mission,
    fence_items,
    home_item,
    rally_items,
    renumber,
    survey_seqs,
)
from .personality import AUTOPILOTS, Autopilot, autopilot_from_heartbeat, resolve_autopilot

__all__ = [
    "AUTOPILOTS",
    "CAMERA_ACTIONS",
    "RETURN_MODES",
    "Autopilot",
    "MissionItem",
    "autopilot_from_heartbeat",
    "build_mission",
    "fence_items",
    "home_item",
    "rally_items",
    "renumber",
    "resolve_autopilot",
    "survey_seqs",
]
