"""A small real field, the emulator on a free UDP port, and a MavlinkVehicle with test timings."""

import inspect
import json
from contextlib import contextmanager

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("pyproj")

from fieldscout.autopilot.emulator import Emulator, free_udp_port
from fieldscout.geo import geodesic_m, load_field
from fieldscout.mission import default_launch
from fieldscout.mission.mavlink_vehicle import MavlinkVehicle

RING = [[1.4500, 43.6000], [1.4505, 43.60015], [1.45035, 43.6004], [1.44985, 43.60025], [1.4500, 43.6000]]
HOME_AMSL = 152.0
#: 10 vehicle seconds per wall second (the loop's decisions take vehicle time too: faster would make
#: the vehicle fly ahead on the old plan while the loop replans), a position every 0.05 s
FAST = {"time_scale": 10.0, "rate_hz": 200.0, "climb_m_s": 5.0}
#: generous limits that only a real fault reaches; short protocol timeouts (the emulator answers
#: within a step) so that resends are quick
TIMINGS = {"hold_s": 1.0, "altitude_m": 10.0, "timeout_s": 0.3, "link_timeout_s": 3.0, "discover_s": 0.2,
           "land_timeout_s": 30.0, "preflight_timeout_s": 5.0, "arrive_timeout_s": 60.0, "link_recover_s": 5.0}


@pytest.fixture
def field(tmp_path):
    p = tmp_path / "field.geojson"
    p.write_text(json.dumps({"type": "Polygon", "coordinates": [RING]}))
    return load_field(p)


@pytest.fixture
def launch(field):
    launch = default_launch(*field.grid.shape)
    if not field.mask[launch]:
        inside = np.flatnonzero(field.mask)
        launch = int(inside[np.argmin(field.grid.distance_m(launch, inside, "euclidean"))])
    return launch


def home_of(field, plot, alt=HOME_AMSL):
    lon, lat = field.centres_lonlat([plot])[0]
    return float(lat), float(lon), alt


@contextmanager
def emulated(field, launch, personality="ardupilot-copter", home=None, **kw):
    """An emulator standing on the launch plot; yields (emulator, the link to give the vehicle)."""
    port = free_udp_port()
    emu = Emulator(port, home or home_of(field, launch), personality=personality, **{**FAST, **kw})
    emu.start()
    try:
        yield emu, f"udpin:127.0.0.1:{port}"
    finally:
        emu.close()
    assert emu.error is None, emu.error


def vehicle(link, field, launch, cost_model, budget, **kw):
    """A MavlinkVehicle with the test timings (only the options its constructor knows)."""
    known = inspect.signature(MavlinkVehicle).parameters
    options = {k: v for k, v in {**TIMINGS, **kw}.items() if k in known}
    return MavlinkVehicle(link, field, cost_model, budget, launch, **options)


def true_errors(emu, field, arrivals):
    """Metres between each booked photo's plot centre and where the emulated vehicle really was."""
    out = []
    for a in arrivals:
        lat, lon = emu.position_at(a.time_boot_ms / 1000.0)
        lon_c, lat_c = field.centres_lonlat([a.plot])[0]
        out.append(float(geodesic_m(lat, lon, lat_c, lon_c)))
    return out
