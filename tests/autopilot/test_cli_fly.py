"""`fieldscout fly` against the emulator (in this process, on a free UDP port), its --resume, and the
autopilot flags of `fieldscout mission`."""

import functools
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.autopilot.emulator import Emulator, Faults, free_udp_port
from fieldscout.errors import CameraError
from fieldscout.mission import CheckedSensor, read_journal

from .conftest import FAST, RING, home_of

FLY = ["--budget", "100", "--hold", "1", "--altitude", "10", "--link-timeout", "2"]


def cli(*args, cwd, timeout=240):
    return subprocess.run([sys.executable, "-m", "fieldscout.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture
def folder(tmp_path, field, launch):
    (tmp_path / "f.geojson").write_text(json.dumps({"type": "Polygon", "coordinates": [RING]}))
    model = fs.mrf.m1(field.grid, mask=field.mask)
    np.save(tmp_path / "truth.npy", model.sample(1, seed=3).astype(np.int8))
    return tmp_path


def emulator(field, launch, **kw):
    port = free_udp_port()
    emu = Emulator(port, home_of(field, launch), **{**FAST, **kw})
    emu.start()
    return emu, f"udpin:127.0.0.1:{port}"


def test_fly_against_the_emulator_writes_the_map_and_the_journal(folder, field, launch):
    inside = np.flatnonzero(field.mask)
    takeoff = int(inside[len(inside) // 2])  # the vehicle put down mid-field, not on the default corner
    assert takeoff != launch
    row, col = divmod(takeoff, field.grid.shape[1])
    emu, link = emulator(field, takeoff, personality="px4")
    try:
        out = cli("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", "--out", "run",
                  "--launch", f"{row},{col}", *FLY, cwd=folder)
    finally:
        emu.close()
    assert out.returncode == 0, out.stderr
    d = folder / "run"
    for name in ("journal.jsonl", "summary.json", "trace.csv", "map.png", "map.tif", "map.tif.aux.xml",
                 "map_prob.tif", "map.geojson", "mission.plan", "mission.waypoints"):
        assert (d / name).exists(), name
    s = json.loads((d / "summary.json").read_text())
    assert s["launch"] == takeoff and s["launch_lat_lon"] == pytest.approx(home_of(field, takeoff)[:2])
    assert s["observations"] >= 4 and s["vehicle"]["autopilot"] == "px4"
    assert s["cost_model"] == "paper" and s["distance_m"] <= 100.0
    journal = read_journal(d / "journal.jsonl")
    assert len(journal.observations) == s["observations"]
    assert journal.header["mission"]["cost_model"]["return_to_launch"] is True  # planned with the way home
    assert journal.header["fly"]["camera"].startswith("sim:/")
    plan = json.loads((d / "mission.plan").read_text())
    assert plan["mission"]["firmwareType"] == 12 and plan["mission"]["plannedHomePosition"][2] == 152.0
    assert emu.landed and not emu.armed and emu.uploads[1] == 1
    assert "Traceback" not in out.stderr


def test_fly_resumes_an_interrupted_flight(folder, field, launch):
    emu, link = emulator(field, launch, faults=Faults(silent_after_reached=7))
    try:
        lost = cli("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", "--out", "run",
                   *FLY, "--budget", "180", cwd=folder)
    finally:
        emu.close()
    assert lost.returncode == 2 and "no MAVLink message" in lost.stderr and "--resume" in lost.stderr
    assert "`fieldscout fly --resume run --connect LINK`" in lost.stderr, lost.stderr  # the link is not kept
    assert "Traceback" not in lost.stderr
    d = folder / "run"
    k = len(read_journal(d / "journal.jsonl").observations)
    assert k >= 1 and not (d / "summary.json").exists()
    refused = cli("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", "--out", "run",
                  *FLY, cwd=folder)
    assert refused.returncode == 2 and "--resume" in refused.stderr
    changed = cli("fly", "--resume", "run", "--connect", link, "--altitude", "35", cwd=folder)
    assert changed.returncode == 2 and "--altitude 35.0: a resumed flight keeps" in changed.stderr, changed.stderr
    moved = cli("fly", "--resume", "run", "--connect", link, "--launch", "0,0", cwd=folder)
    assert moved.returncode == 2 and "--launch 0,0: the resumed mission took off from" in moved.stderr, moved.stderr
    emu, link = emulator(field, launch)  # the vehicle back on the ground, a new link
    try:
        resumed = cli("fly", "--resume", "run", "--connect", link, cwd=folder)
    finally:
        emu.close()
    assert resumed.returncode == 0, resumed.stderr
    s = json.loads((d / "summary.json").read_text())
    journal = read_journal(d / "journal.jsonl")
    assert s["observations"] == len(journal.observations) > k
    assert emu.landed
    # a finished flight is a record: neither resumed nor flown over without --force
    before = (d / "summary.json").read_bytes()
    anew = ("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", "--out", "run", *FLY)
    for again in (("fly", "--resume", "run", "--connect", link), anew):
        out = cli(*again, cwd=folder)
        assert out.returncode == 2 and "finished" in out.stderr and len(out.stderr.strip().splitlines()) == 1, \
            out.stderr
    assert (d / "summary.json").read_bytes() == before
    wrong = cli("mission", "--resume", "run", cwd=folder)  # a flight is not a simulation to replay
    assert wrong.returncode == 2 and "fieldscout fly --resume run" in wrong.stderr, wrong.stderr


def test_bad_fly_flags_are_one_line_exit_2(folder):
    cases = [
        ("fly", "--field", "f.geojson", "--camera", "sim:truth.npy"),  # no --connect
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy", "--altitude",
         "0"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "no_such_module:Camera"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "no-such-camera"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy", "--crs",
         "EPSG:999999"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy", "--autopilot",
         "inav"),
        ("fly", "--connect", "bogus:xx", "--field", "f.geojson", "--camera", "sim:truth.npy"),  # pymavlink's parse
        ("fly", "--connect", "udp:999.1.1.1:14550", "--field", "f.geojson", "--camera", "sim:truth.npy"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy#abc"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", ".x:Y"),
        ("fly", "--connect", "f.geojson", "--field", "f.geojson", "--camera", "sim:truth.npy"),  # a file, no device
        ("fly", "--connect", "udpin:0.0.0.0:99999", "--field", "f.geojson", "--camera", "sim:truth.npy"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy", "--hold",
         "1e308"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy", "--system-id",
         "256"),
        ("fly", "--connect", "udp:127.0.0.1:9", "--field", "f.geojson", "--camera", "sim:truth.npy",
         "--min-battery", "90", "--takeoff-battery", "10"),
        ("mission", "--field", "f.geojson", "--fence-margin", "1e308"),
        ("mission", "--field", "f.geojson", "--altitude", "1e308"),
        ("mission", "--fence-margin", "-1"),
        ("mission", "--return", "hover"),
    ]
    for args in cases:
        out = cli(*args, cwd=folder, timeout=120)
        lines = [x for x in out.stderr.strip().splitlines() if x.strip()]
        assert out.returncode == 2 and len(lines) == 1 and "error" in lines[0], (args, out.stderr)
        if args[1] == "--connect" and not args[2].startswith("udp:127"):
            assert args[2] in lines[0] and "link" in lines[0], lines[0]  # it names the link it could not open
        assert not (folder / "fieldscout-fly").exists(), args  # a refused flight leaves no empty folder


def test_mission_writes_files_for_the_autopilot_asked_for(folder):
    args = ["--field", "f.geojson", "--strategy", "lattice", "--budget", "150"]
    out = cli("mission", *args, "--out", "px4", "--autopilot", "px4", "--home-alt", "150", "--altitude", "30",
              "--hold", "2", "--fence", "none", cwd=folder)
    assert out.returncode == 0, out.stderr
    plan = json.loads((folder / "px4" / "mission.plan").read_text())
    items = plan["mission"]["items"]
    assert plan["mission"]["firmwareType"] == 12 and plan["mission"]["plannedHomePosition"][2] == 150.0
    assert items[0]["command"] == 22 and items[0]["Altitude"] == 30.0 and plan["geoFence"]["polygons"] == []
    for name in ("map.tif", "map_prob.tif", "map_northup.tif", "map.geojson", "mission.waypoints"):
        assert (folder / "px4" / name).exists() and name in out.stdout, name
    assert "warning" not in out.stderr
    bare = cli("mission", *args, "--out", "bare", cwd=folder)
    assert bare.returncode == 0, bare.stderr
    warned = [x for x in bare.stderr.splitlines() if "--home-alt" in x]
    assert len(warned) == 1 and "Warning" not in bare.stderr and "warnings.warn" not in bare.stderr


CAMERAS = '''
class Boom:
    """Works twice, then its cable comes loose."""
    def __init__(self, field, vehicle, n_classes, options):
        self.n = 0
    def observe(self, plot):
        self.n += 1
        if self.n > 2:
            raise RuntimeError("camera cable unplugged")
        return 0
    def likelihood(self, observed):
        return None

class Positional:
    def __init__(self, fov):
        pass
'''


def test_a_failing_camera_plug_in_stops_the_flight_cleanly(folder, field, launch):
    (folder / "mycams.py").write_text(CAMERAS)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), os.environ.get("PYTHONPATH", "")])}
    emu, link = emulator(field, launch)
    try:
        run = functools.partial(subprocess.run, cwd=folder, capture_output=True, text=True, timeout=240, env=env)
        early = run([sys.executable, "-m", "fieldscout.cli", "fly", "--connect", link, "--field", "f.geojson",
                     "--camera", "mycams:Positional", "--out", "early", *FLY])
        assert early.returncode == 2 and "does not start with fieldscout's keywords" in early.stderr, early.stderr
        assert not emu.armed
        boom = run([sys.executable, "-m", "fieldscout.cli", "fly", "--connect", link, "--field", "f.geojson",
                    "--camera", "mycams:Boom", "--out", "boom", *FLY])
    finally:
        emu.close()
    assert boom.returncode == 2 and "Traceback" not in boom.stderr, boom.stderr
    last = boom.stderr.strip().splitlines()[-1]
    assert "camera --camera mycams:Boom failed at plot" in last and "camera cable unplugged" in last, last
    assert "fieldscout fly --resume boom" in last  # the two photos are kept
    assert len(read_journal(folder / "boom" / "journal.jsonl").observations) == 2
    assert emu.landed and not emu.armed  # sent home before the error was told


def test_checked_sensor_names_what_a_camera_told():
    class Odd:
        def __init__(self, answer, row):
            self.answer, self.row = answer, row

        def observe(self, plot):
            return self.answer

        def likelihood(self, observed):
            return self.row

    assert CheckedSensor(Odd(np.int64(2), None), 4).observe(0) == 2
    for answer in (4, -1, 1.0, "1", True, None):
        with pytest.raises(CameraError, match=r"not a class 0\.\.3"):
            CheckedSensor(Odd(answer, None), 4).observe(7)
    for row in ([1, 0, 0], [0, 0, 0, 0], [1, -1, 0, 0], [np.nan, 1, 1, 1]):
        with pytest.raises(CameraError, match="likelihood of class 1"):
            CheckedSensor(Odd(1, row), 4).likelihood(1)


def test_a_forced_flight_that_cannot_start_loses_nothing(folder):
    """--force replaced the folder's finished mission as soon as it was given: a link that did not
    open, or a camera that did not start, left the old photos without their summary."""
    planned = cli("mission", "--field", "f.geojson", "--budget", "40", "--no-learn", "--out", "run", cwd=folder)
    assert planned.returncode == 0, planned.stderr
    before = {p.name: p.read_bytes() for p in (folder / "run").iterdir() if p.is_file()}
    for bad in (["--connect", "tcp:127.0.0.1:1", "--camera", "sim:truth.npy"],
                ["--connect", "udp:127.0.0.1:9", "--camera", "json:nosuch"]):
        out = cli("fly", *bad, "--field", "f.geojson", *FLY, "--force", "--out", "run", cwd=folder, timeout=120)
        assert out.returncode == 2 and "--resume" not in out.stderr, out.stderr
        after = {p.name: p.read_bytes() for p in (folder / "run").iterdir() if p.is_file()}
        assert after == before


def test_a_forced_flight_refused_at_pre_flight_loses_nothing(folder, field, launch):
    """The link opens and the camera starts, but the vehicle cannot take off (a flat battery): the
    pre-flight checks ran only at take-off, after the old flight had given way."""
    first, link = emulator(field, launch)
    try:
        flown = cli("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", *FLY,
                    "--out", "run", cwd=folder)
    finally:
        first.close()
    assert flown.returncode == 0, flown.stderr
    before = {p.name: p.read_bytes() for p in (folder / "run").iterdir() if p.is_file()}
    flat, link = emulator(field, launch, battery_pct=30.0)
    try:
        out = cli("fly", "--connect", link, "--field", "f.geojson", "--camera", "sim:truth.npy", *FLY, "--force",
                  "--out", "run", cwd=folder)
    finally:
        flat.close()
    assert out.returncode == 2 and "battery at 30 %" in out.stderr and "Traceback" not in out.stderr, out.stderr
    assert {p.name: p.read_bytes() for p in (folder / "run").iterdir() if p.is_file()} == before
