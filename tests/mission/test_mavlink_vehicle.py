import json

import numpy as np
import pytest

pytest.importorskip("pymavlink")
pytest.importorskip("pyproj")

import itertools

import fieldscout as fs
from fieldscout.geo import load_field
from fieldscout.mission import default_launch, paper_cost_model, read_journal, run_mission
from fieldscout.mission.mavlink_vehicle import LinkLostError, MavlinkVehicle

from .mavlink_emulator import Emulator, free_port

RING = [[1.4500, 43.6000], [1.4505, 43.60015], [1.45035, 43.6004], [1.44985, 43.60025], [1.4500, 43.6000]]


@pytest.fixture
def field(tmp_path):
    p = tmp_path / "field.geojson"
    p.write_text(json.dumps({"type": "Polygon", "coordinates": [RING]}))
    return load_field(p)


def _launch(field):
    launch = default_launch(*field.grid.shape)
    if not field.mask[launch]:
        inside = np.flatnonzero(field.mask)
        launch = int(inside[np.argmin(field.grid.distance_m(launch, inside, "euclidean"))])
    return launch


def _emulator(field, launch, **kw):
    port = free_port()
    lon, lat = field.centres_lonlat([launch])[0]
    emu = Emulator(port, (lat, lon), **kw)
    emu.start()
    return emu, port


def test_replanning_mission_flies_end_to_end_against_the_emulator(field, tmp_path):
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=4)[0]
    launch = _launch(field)
    emu, port = _emulator(field, launch, drop_first_count=True)
    try:
        uav = MavlinkVehicle(f"udpin:127.0.0.1:{port}", field, paper_cost_model(), 400.0, launch,
                             timeout_s=0.3, link_timeout_s=3.0)
        res = run_mission(truth, model, "replanning", "paper", 400.0, launch=launch, vehicle=uav,
                          strategy_options={"n_goals": 5}, journal=tmp_path / "journal.jsonl", header={})
    finally:
        emu.close()
    s = res.summary
    assert s["observations"] > 10 and all(field.mask[p] for p in res.path)
    assert uav.uploads >= 2 and emu.uploads == uav.uploads  # re-uploaded after a replan
    assert uav.resends >= 1  # the first MISSION_COUNT was dropped and resent
    assert emu.reached >= s["observations"]
    # the distance is measured from the reported positions: close to the straight legs flown
    stops = [launch, *res.path]
    straight = sum(float(field.grid.distance_m(a, b, "euclidean")) for a, b in itertools.pairwise(stops))
    assert 0.95 * straight <= uav.distance_m <= 1.05 * straight + 1.0
    assert uav.distance_m <= 400.0 + 1e-6


def test_lost_link_raises_and_keeps_the_journal(field, tmp_path):
    model = fs.mrf.m1(field.grid, mask=field.mask)
    truth = model.sample(1, seed=5)[0]
    launch = _launch(field)
    emu, port = _emulator(field, launch, silent_after_reached=6)
    try:
        uav = MavlinkVehicle(f"udpin:127.0.0.1:{port}", field, paper_cost_model(), 400.0, launch,
                             timeout_s=0.3, link_timeout_s=1.0)
        with pytest.raises(LinkLostError, match="no MAVLink message"):
            run_mission(truth, model, "replanning", "paper", 400.0, launch=launch, vehicle=uav,
                        journal=tmp_path / "journal.jsonl", header={})
    finally:
        emu.close()
    records = read_journal(tmp_path / "journal.jsonl").observations
    assert 1 <= len(records) <= 6


def test_budget_reserve_sends_the_vehicle_home(field):
    launch = _launch(field)
    emu, port = _emulator(field, launch)
    try:
        uav = MavlinkVehicle(f"udpin:127.0.0.1:{port}", field, paper_cost_model(), 5.0, launch,
                             timeout_s=0.3, link_timeout_s=3.0)
        far = int(np.flatnonzero(field.mask)[0])
        with pytest.raises(fs.FieldscoutError, match="return"):
            uav.fly_to(far)
        assert emu.rtl
    finally:
        emu.close()
