import json
import subprocess
import sys

import numpy as np
import pytest

from fieldscout.geo import geodesic_m, load_field

from .conftest import RING, write_json

pytest.importorskip("pyproj")

WGS84_PRJ = ('GEOGCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563]],PRIMEM["Greenwich",0],'
             'UNIT["degree",0.0174532925199433]]')


@pytest.mark.parametrize("wrap", ["polygon", "feature", "collection", "multi"])
def test_geojson_variants_give_the_same_grid(tmp_path, wrap):
    poly = {"type": "Polygon", "coordinates": [RING]}
    obj = {"polygon": poly, "feature": {"type": "Feature", "properties": {}, "geometry": poly},
           "collection": {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": poly}]},
           "multi": {"type": "MultiPolygon", "coordinates": [[RING]]}}[wrap]
    f = load_field(write_json(tmp_path / "field.geojson", obj))
    assert f.epsg == 32631 and f.source_crs == "EPSG:4326"
    # the mask's area matches the polygon's within a plot-wide band of its perimeter
    area = f.boundary_utm.area
    assert abs(f.mask.sum() * 9.0 - area) < f.boundary_utm.length * 3.0
    assert 0.9 * area / 9 < f.mask.sum() < 1.1 * area / 9
    # the grid is turned to the longest edge: it covers the polygon tightly
    assert f.grid.n_plots * 9.0 < 1.35 * area


def test_kml_and_shapefile_match_geojson(tmp_path):
    shapefile = pytest.importorskip("shapefile")
    ref = load_field(write_json(tmp_path / "f.geojson", {"type": "Polygon", "coordinates": [RING]}))
    coords = " ".join(f"{lon},{lat},0" for lon, lat in RING)
    kml = (f'<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon>'
           f"<outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>"
           "</Polygon></Placemark></kml>")
    (tmp_path / "f.kml").write_text(kml)
    with shapefile.Writer(str(tmp_path / "f"), shapeType=shapefile.POLYGON) as w:
        w.field("name", "C")
        w.poly([RING[::-1]])
        w.record("field")
    (tmp_path / "f.prj").write_text(WGS84_PRJ)
    for path in (tmp_path / "f.kml", tmp_path / "f.shp"):
        f = load_field(path)
        assert f.grid.shape == ref.grid.shape and np.array_equal(f.mask, ref.mask)


def test_given_bearing_turns_the_grid(tmp_path):
    p = write_json(tmp_path / "f.geojson", {"type": "Polygon", "coordinates": [RING]})
    north = load_field(p, bearing_deg=0.0)  # true north: in UTM zone 31 at 1.45° E, grid north is 1.1° off
    (lon0, lat0), (lon1, lat1) = north.to_lonlat(np.array([north.origin, north.origin + 100.0 * north.axes[0]]))
    assert lon1 == pytest.approx(lon0, abs=1e-7) and lat1 > lat0  # within a centimetre over 100 m
    assert north.rows_bearing_deg == pytest.approx(0.0, abs=1e-6) or north.rows_bearing_deg == pytest.approx(180.0)
    for bearing in (30.0, 123.4):
        assert load_field(p, bearing_deg=bearing).rows_bearing_deg == pytest.approx(bearing, abs=1e-6)


def test_a_tenth_of_a_degree_does_not_turn_the_grid(tmp_path):
    """The launch corner (bottom-left plot) of a square field, drawn with a millimetre's rounding
    either way or given rows a tenth of a degree either side of east-west, is the same corner."""
    def square(dlat):  # ~80 m a side; dlat stretches the north-south sides a little
        lat2 = 43.6 + 0.00072 + dlat
        return {"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.451, 43.6], [1.451, lat2], [1.45, lat2],
                                                     [1.45, 43.6]]]}

    corners = set()
    for k, (dlat, bearing) in enumerate([(1e-6, None), (-1e-6, None), (0.0, 89.9), (0.0, 90.1), (0.0, 270.1)]):
        f = load_field(write_json(tmp_path / f"f{k}.geojson", square(dlat)), bearing_deg=bearing)
        lon, lat = f.centres_lonlat([(f.grid.shape[0] - 1) * f.grid.shape[1]])[0]
        corners.add((lon < 1.4505, lat < 43.6004))
        assert abs(f.rows_bearing_deg - 90.0) < 0.2
    assert corners == {(True, True)}  # the south-west corner every time


@pytest.mark.parametrize(
    ("obj", "needle"),
    [({"type": "Point", "coordinates": [1.45, 43.6]}, "no Polygon"),
     ({"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.452, 43.602], [1.452, 43.6], [1.45, 43.601],
                                           [1.45, 43.6]]]}, "self-intersecting"),
     ({"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.452, 43.602], [1.452, 43.6], [1.45, 43.602],
                                           [1.45, 43.6]]]}, "crosses itself"),
     ({"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.451, 43.6], [1.452, 43.6], [1.45, 43.6]]]}, "area"),
     ({"type": "Polygon", "coordinates": [[[44.9, -93.2], [44.91, -93.2], [44.91, -93.21], [44.9, -93.2]]]},
      "off the globe"),
     ({"type": "Polygon", "coordinates": [[[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]]}, "too large")],
)
def test_bad_boundaries_are_named(tmp_path, obj, needle):
    with pytest.raises(ValueError, match=needle):
        load_field(write_json(tmp_path / "f.geojson", obj))


def test_geodesic_distance_on_the_ellipsoid():
    # one degree of latitude at the equator and at the pole (WGS84: 110574.4 m, 111693.9 m)
    assert geodesic_m(0.0, 0.0, 1.0, 0.0) == pytest.approx(110574.389, abs=1e-2)
    assert geodesic_m(89.0, 0.0, 90.0, 0.0) == pytest.approx(111693.9, abs=1.0)
    d = geodesic_m(np.array([43.6, 43.6]), 1.45, 43.6, np.array([1.45, 1.46]))
    assert d.shape == (2,) and d[0] == 0.0 and d[1] == pytest.approx(807.431, abs=1e-3)
    assert isinstance(geodesic_m(43.6, 1.45, 43.61, 1.45), float)


def test_cli_mission_on_a_field(tmp_path):
    write_json(tmp_path / "field.geojson", {"type": "Polygon", "coordinates": [RING]})
    out = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--field", "field.geojson", "--budget",
                          "500", "--out", "o"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for name in ("map.tif", "map.geojson", "mission.plan", "mission.waypoints", "summary.json"):
        assert (tmp_path / "o" / name).exists()
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    lat, lon = summary["launch_lat_lon"]  # where the pilot puts the vehicle down
    assert min(p[1] for p in RING) <= lat <= max(p[1] for p in RING)
    assert min(p[0] for p in RING) <= lon <= max(p[0] for p in RING)
    assert 0 <= summary["rows_bearing_deg"] < 180
    # the boundary moved (a new survey of the field) under a journal: its plots are elsewhere now
    shifted = [[x + 2e-5, y] for x, y in RING]
    write_json(tmp_path / "field.geojson", {"type": "Polygon", "coordinates": [shifted]})
    moved = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--resume", "o"], cwd=tmp_path,
                           capture_output=True, text=True, timeout=120)
    assert moved.returncode == 2 and "not where the flight started" in moved.stderr, moved.stderr
    bad = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--field", "nope.kml"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_a_mission_plan_longer_than_the_autopilot_stores_is_warned_about(tmp_path):
    """The default 4500 m over a hectare photographs 528 plots: 1058 items, more than an ArduPilot
    without SD-card storage holds (about 700), fewer than PX4's 2000."""
    ring = [[1.4500, 43.6000], [1.4512, 43.6000], [1.4512, 43.6009], [1.4500, 43.6009], [1.4500, 43.6000]]
    write_json(tmp_path / "field.geojson", {"type": "Polygon", "coordinates": [ring]})
    said = {}
    for autopilot in ("ardupilot-copter", "px4"):
        out = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--field", "field.geojson",
                              "--strategy", "lattice", "--no-learn", "--autopilot", autopilot, "--home-alt", "150",
                              "--out", autopilot], cwd=tmp_path, capture_output=True, text=True, timeout=300)
        assert out.returncode == 0, out.stderr
        items = json.loads((tmp_path / autopilot / "mission.plan").read_text())["mission"]["items"]
        assert len(items) > 1000
        said[autopilot] = out.stderr
    assert "mission items; an ArduPilot without SD-card mission storage stores about 700" in said["ardupilot-copter"]
    assert "mission items" not in said["px4"]
