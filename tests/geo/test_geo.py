import json
import subprocess
import sys

import numpy as np
import pytest

import fieldscout as fs
from fieldscout.geo import load_field, write_geojson, write_geotiff, write_qgc_plan, write_wpl
from fieldscout.mission import run_mission

pytest.importorskip("pyproj")

# a ~0.5 ha quadrilateral near Toulouse (UTM 31N), lon, lat as RFC 7946 wants
RING = [[1.4500, 43.6000], [1.4510, 43.6003], [1.4507, 43.6008], [1.4497, 43.6005], [1.4500, 43.6000]]


def write(tmp_path, obj, name="field.geojson"):
    p = tmp_path / name
    p.write_text(json.dumps(obj))
    return p


@pytest.mark.parametrize("wrap", ["polygon", "feature", "collection", "multi"])
def test_geojson_variants_give_the_same_grid(tmp_path, wrap):
    poly = {"type": "Polygon", "coordinates": [RING]}
    obj = {"polygon": poly, "feature": {"type": "Feature", "properties": {}, "geometry": poly},
           "collection": {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": poly}]},
           "multi": {"type": "MultiPolygon", "coordinates": [[RING]]}}[wrap]
    f = load_field(write(tmp_path, obj))
    assert f.epsg == 32631
    # the mask's area matches the polygon's within a plot-wide band of its perimeter
    area = f.boundary_utm.area
    assert abs(f.mask.sum() * 9.0 - area) < f.boundary_utm.length * 3.0
    assert 0.9 * area / 9 < f.mask.sum() < 1.1 * area / 9
    # the grid is turned to the longest edge: it covers the polygon tightly
    assert f.grid.n_plots * 9.0 < 1.35 * area


def test_kml_and_shapefile_match_geojson(tmp_path):
    shapefile = pytest.importorskip("shapefile")
    ref = load_field(write(tmp_path, {"type": "Polygon", "coordinates": [RING]}))
    coords = " ".join(f"{lon},{lat},0" for lon, lat in RING)
    kml = (f'<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon>'
           f"<outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>"
           "</Polygon></Placemark></kml>")
    (tmp_path / "f.kml").write_text(kml)
    with shapefile.Writer(str(tmp_path / "f"), shapeType=shapefile.POLYGON) as w:
        w.field("name", "C")
        w.poly([RING[::-1]])
        w.record("field")
    for path in (tmp_path / "f.kml", tmp_path / "f.shp"):
        f = load_field(path)
        assert f.grid.shape == ref.grid.shape and np.array_equal(f.mask, ref.mask)


def test_given_bearing_turns_the_grid(tmp_path):
    p = write(tmp_path, {"type": "Polygon", "coordinates": [RING]})
    north = load_field(p, bearing_deg=0.0)
    assert abs(north.axes[0][0]) < 1e-9 and north.axes[0][1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("obj", "needle"),
    [({"type": "Point", "coordinates": [1.45, 43.6]}, "no Polygon"),
     ({"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.452, 43.602], [1.452, 43.6], [1.45, 43.601],
                                           [1.45, 43.6]]]}, "self-intersecting"),
     ({"type": "Polygon", "coordinates": [[[1.45, 43.6], [1.451, 43.6], [1.452, 43.6], [1.45, 43.6]]]}, "area"),
     ({"type": "Polygon", "coordinates": [[[44.9, -93.2], [44.91, -93.2], [44.91, -93.21], [44.9, -93.2]]]},
      "off the globe"),
     ({"type": "Polygon", "coordinates": [[[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]]]}, "too large")],
)
def test_bad_boundaries_are_named(tmp_path, obj, needle):
    with pytest.raises(ValueError, match=needle):
        load_field(write(tmp_path, obj))


def test_maps_and_missions_out(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    mavwp = pytest.importorskip("pymavlink.mavwp")
    f = load_field(write(tmp_path, {"type": "Polygon", "coordinates": [RING]}))
    model = fs.mrf.m1(f.grid, mask=f.mask)
    truth = model.sample(1, seed=2)[0]
    res = run_mission(truth, model, "replanning", "paper", budget=600.0)
    tif = write_geotiff(res.posterior, f, tmp_path / "map.tif")
    with rasterio.open(tif) as ds:
        assert ds.crs.to_epsg() == 32631 and ds.count == 4 + 3
        assert ds.descriptions[0] == "mpm_class"
        band = ds.read(1)
        assert np.all(band[~f.mask.reshape(f.grid.shape)] == -1.0)
        assert np.array_equal(band[f.mask.reshape(f.grid.shape)], res.estimate[f.mask.reshape(f.grid.shape)])
        # pixel (0, 0)'s centre is plot 0's centre
        x, y = ds.xy(0, 0)
        assert np.allclose([x, y], f.centres_utm([0])[0], atol=1e-6)
    gj = json.loads(write_geojson(res.posterior, f, tmp_path / "map.geojson").read_text())
    assert len(gj["features"]) == int(f.mask.sum())
    assert {"mpm_class", "confidence", "observed", "p_class_0"} <= set(gj["features"][0]["properties"])
    plan = json.loads(write_qgc_plan(f, res.launch, res.path, tmp_path / "m.plan").read_text())
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and plan["mission"]["version"] == 2
    items = plan["mission"]["items"]
    assert len(items) == len(res.path) + 1 and items[-1]["command"] == 20 and items[0]["command"] == 16
    assert plan["geoFence"]["polygons"][0]["inclusion"] is True
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(write_wpl(f, res.launch, res.path, tmp_path / "m.waypoints")))
    assert n == len(res.path) + 2
    first = f.centres_lonlat([res.path[0]])[0]
    assert loader.wp(1).command == 16 and loader.wp(n - 1).command == 20
    assert loader.wp(1).x == pytest.approx(first[1], abs=1e-7) and loader.wp(1).y == pytest.approx(first[0], abs=1e-7)


def test_cli_mission_on_a_field(tmp_path):
    write(tmp_path, {"type": "Polygon", "coordinates": [RING]})
    out = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--field", "field.geojson", "--budget",
                          "500", "--out", "o"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    for name in ("map.tif", "map.geojson", "mission.plan", "mission.waypoints", "summary.json"):
        assert (tmp_path / "o" / name).exists()
    bad = subprocess.run([sys.executable, "-m", "fieldscout.cli", "mission", "--field", "nope.kml"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
