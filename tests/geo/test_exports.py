"""Every exported file checked against the format its reader expects: QGroundControl's plan
format (key by key), ``QGC WPL 110`` as pymavlink's mavwp reads it, RFC 7946 winding, and
GeoTIFFs as GDAL (rasterio) opens them."""

import ctypes
import glob
import json
import math
import os
import warnings

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav
from shapely.geometry import Point, Polygon

from fieldscout.autopilot import AUTOPILOTS, resolve_autopilot
from fieldscout.errors import InputError
from fieldscout.geo import (
    CLASS_NODATA,
    PROB_NODATA,
    HomeAltitudeWarning,
    class_labels,
    fence_rings,
    write_geojson,
    write_geotiff,
    write_map_rasters,
    write_qgc_plan,
    write_wpl,
)

from .conftest import HOME_ALT

rasterio = pytest.importorskip("rasterio")
mavwp = pytest.importorskip("pymavlink.mavwp")


def strict_json(text):
    def no_constant(name):
        raise AssertionError(f"{name} is not JSON")

    return json.loads(text, parse_constant=no_constant)


def is_number(v):
    return isinstance(v, int | float) and not isinstance(v, bool)


# ------------------------------------------------------------------------------------------ .plan
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_plan_follows_qgc_plan_format(tmp_path, small_field, autopilot):
    f, _, launch, route = small_field
    ap = resolve_autopilot(autopilot)
    path = write_qgc_plan(f, launch, route, tmp_path / "m.plan", autopilot=autopilot, home_alt_m=HOME_ALT,
                          cruise_speed=12.0, hover_speed=4.0, rally_plots=[launch])
    plan = strict_json(path.read_text())

    assert set(plan) == {"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"}
    assert plan["fileType"] == "Plan" and plan["version"] == 1 and isinstance(plan["groundStation"], str)

    m = plan["mission"]
    assert set(m) == {"version", "firmwareType", "vehicleType", "cruiseSpeed", "hoverSpeed",
                      "globalPlanAltitudeMode", "plannedHomePosition", "items"}
    assert m["version"] == 2
    assert (m["firmwareType"], m["vehicleType"]) == {"ardupilot-copter": (3, 2), "ardupilot-plane": (3, 1),
                                                     "px4": (12, 2)}[autopilot]
    assert (m["cruiseSpeed"], m["hoverSpeed"]) == (12.0, 4.0)
    assert m["globalPlanAltitudeMode"] == 1  # QGC AltitudeModeRelative
    home_lon, home_lat = f.centres_lonlat([launch])[0]
    assert m["plannedHomePosition"] == pytest.approx([home_lat, home_lon, HOME_ALT], abs=1e-12)

    items = m["items"]
    assert items, "a plan must contain at least one mission item"
    for j, it in enumerate(items, start=1):
        assert it["type"] == "SimpleItem" and it["doJumpId"] == j and it["autoContinue"] is True
        assert len(it["params"]) == 7 and all(v is None or is_number(v) for v in it["params"])
        assert is_number(it["command"]) and is_number(it["frame"])
        if it["command"] in (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_CMD_NAV_TAKEOFF, mav.MAV_CMD_NAV_LAND):
            assert set(it) == {"AMSLAltAboveTerrain", "Altitude", "AltitudeMode", "autoContinue", "command",
                               "doJumpId", "frame", "params", "type"}
            assert it["frame"] == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT and it["AltitudeMode"] == 1
            assert it["Altitude"] == it["params"][6] and it["AMSLAltAboveTerrain"] is None
        else:
            assert set(it) == {"autoContinue", "command", "doJumpId", "frame", "params", "type"}
            assert it["frame"] == mav.MAV_FRAME_MISSION
    # home is plannedHomePosition, never an item; takeoff first, RTL last, the route in between
    assert items[0]["command"] == mav.MAV_CMD_NAV_TAKEOFF and items[0]["params"][6] == 20.0
    assert items[-1]["command"] == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
    wps = [it for it in items if it["command"] == mav.MAV_CMD_NAV_WAYPOINT]
    expect = f.centres_lonlat(route)
    assert np.allclose([it["params"][4:6] for it in wps], expect[:, ::-1], rtol=0, atol=1e-12)
    hold = [it["params"][0] for it in wps]
    assert hold == ([0.0] * len(route) if ap.value == "ardupilot-plane" else [4.0] * len(route))

    fence = plan["geoFence"]
    assert set(fence) == {"version", "circles", "polygons"} and fence["version"] == 2 and fence["circles"] == []
    assert len(fence["polygons"]) == 1
    poly = fence["polygons"][0]
    assert set(poly) == {"inclusion", "polygon", "version"} and poly["inclusion"] is True and poly["version"] == 1
    ring = Polygon([(lon, lat) for lat, lon in poly["polygon"]])
    assert len(poly["polygon"]) >= 3 and poly["polygon"][0] != poly["polygon"][-1]
    assert not ring.exterior.is_ccw  # clockwise, as the plan format asks
    assert ring.contains(f.boundary_lonlat) and ring.contains(Point(home_lon, home_lat))

    rally = plan["rallyPoints"]
    assert set(rally) == {"version", "points"} and rally["version"] == 2
    assert np.allclose(rally["points"], [[home_lat, home_lon, 20.0]], rtol=0, atol=1e-12)


def test_plan_without_home_altitude_warns_and_old_keywords_work(tmp_path, small_field):
    f, _, launch, route = small_field
    with pytest.warns(HomeAltitudeWarning, match="home_alt_m"):
        plan = strict_json(write_qgc_plan(f, launch, route, tmp_path / "m.plan").read_text())
    assert plan["mission"]["plannedHomePosition"][2] == 0.0
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plan = strict_json(write_qgc_plan(f, launch, route, tmp_path / "p.plan", firmware=12, vehicle=2,
                                          home_alt_m=HOME_ALT).read_text())
    assert plan["mission"]["firmwareType"] == 12
    with pytest.raises(InputError, match="contradict"):
        write_qgc_plan(f, launch, route, tmp_path / "x.plan", autopilot="px4", firmware=3, home_alt_m=0.0)


def test_fence_modes(small_field):
    f, _, launch, _ = small_field
    (lat, lon), = fence_rings(f, launch=launch, margin_m=0.0)
    hull = Polygon(zip(lon, lat, strict=True))
    assert not hull.exterior.is_ccw and hull.buffer(1e-9).contains(f.boundary_lonlat)
    (lat, lon), = fence_rings(f, mode="boundary")
    assert Polygon(zip(lon, lat, strict=True)).normalize().equals_exact(
        Polygon(f.boundary_lonlat.exterior).normalize(), 1e-9)
    assert fence_rings(f, mode="none") == []
    with pytest.raises(InputError, match="fence mode"):
        fence_rings(f, mode="circle")


# ------------------------------------------------------------------------------------- waypoints
@pytest.mark.parametrize("autopilot", AUTOPILOTS)
def test_waypoints_read_back_by_mavwp(tmp_path, small_field, autopilot):
    f, _, launch, route = small_field
    ap = resolve_autopilot(autopilot)
    path = write_wpl(f, launch, route, tmp_path / "m.waypoints", autopilot=autopilot, home_alt_m=HOME_ALT)
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    wps = [loader.wp(i) for i in range(n)]
    assert [w.seq for w in wps] == list(range(n))
    # line 0: home, absolute frame, AMSL altitude (the format's rule, for every autopilot)
    home_lon, home_lat = f.centres_lonlat([launch])[0]
    assert (wps[0].command, wps[0].frame, wps[0].current) == (mav.MAV_CMD_NAV_WAYPOINT, mav.MAV_FRAME_GLOBAL, 1)
    assert (wps[0].x, wps[0].y, wps[0].z) == pytest.approx((home_lat, home_lon, HOME_ALT), abs=1e-8)
    assert wps[1].command == mav.MAV_CMD_NAV_TAKEOFF and wps[1].z == 20.0
    assert wps[-1].command == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH
    survey = [w for w in wps[2:] if w.command == mav.MAV_CMD_NAV_WAYPOINT]
    expect = f.centres_lonlat(route)
    assert np.allclose([(w.x, w.y) for w in survey], expect[:, ::-1], rtol=0, atol=1e-8)
    assert all(w.frame == mav.MAV_FRAME_GLOBAL_RELATIVE_ALT and w.z == 20.0 for w in survey)
    triggers = [w.command for w in wps if w.command in (mav.MAV_CMD_DO_DIGICAM_CONTROL,
                                                        mav.MAV_CMD_IMAGE_START_CAPTURE)]
    cam = mav.MAV_CMD_IMAGE_START_CAPTURE if ap.value == "px4" else mav.MAV_CMD_DO_DIGICAM_CONTROL
    assert triggers == [cam] * len(route)
    assert all(w.current == 0 for w in wps[1:]) and all(w.autocontinue == 1 for w in wps)
    if ap.value == "px4":  # NaN yaw survives the text format
        assert all(math.isnan(w.param4) for w in survey)


# --------------------------------------------------------------------------------------- GeoJSON
def test_geojson_rings_are_counter_clockwise(tmp_path, small_field):
    f, post, _, _ = small_field
    gj = strict_json(write_geojson(post, f, tmp_path / "map.geojson").read_text())
    assert gj["type"] == "FeatureCollection" and len(gj["features"]) == int(f.mask.sum())
    labels = class_labels(post.model.n_classes)
    for feat in gj["features"]:
        ring = feat["geometry"]["coordinates"][0]
        assert ring[0] == ring[-1] and len(ring) == 5
        assert Polygon(ring).exterior.is_ccw  # RFC 7946 §3.1.6: exterior rings counter-clockwise
        p = feat["properties"]
        assert 0 <= p["mpm_class"] < post.model.n_classes and p["class_label"] == labels[p["mpm_class"]]
        assert {"confidence", "observed", "p_class_0"} <= set(p)
    # plot 0's polygon contains plot 0's centre
    first = next(ft for ft in gj["features"] if ft["properties"]["plot"] == int(np.flatnonzero(f.mask)[0]))
    c = f.centres_lonlat([first["properties"]["plot"]])[0]
    assert Polygon(first["geometry"]["coordinates"][0]).contains(Point(*c))


# --------------------------------------------------------------------------------------- GeoTIFF
def gdal_category_names(path):
    """Category names as GDAL itself reports them (rasterio has no API for them), through the
    libgdal that rasterio ships."""
    libs = glob.glob(os.path.join(os.path.dirname(rasterio.__file__) + ".libs", "libgdal*"))
    if not libs:
        pytest.skip("rasterio's libgdal not found")
    lib = ctypes.CDLL(libs[0])
    lib.GDALAllRegister()
    lib.GDALOpen.restype, lib.GDALOpen.argtypes = ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_int]
    lib.GDALGetRasterBand.restype, lib.GDALGetRasterBand.argtypes = ctypes.c_void_p, [ctypes.c_void_p, ctypes.c_int]
    lib.GDALGetMetadata.restype, lib.GDALGetMetadata.argtypes = ctypes.c_void_p, [ctypes.c_void_p, ctypes.c_char_p]
    lib.GDALGetRasterCategoryNames.restype = ctypes.POINTER(ctypes.c_char_p)
    lib.GDALGetRasterCategoryNames.argtypes = [ctypes.c_void_p]
    lib.GDALClose.argtypes = [ctypes.c_void_p]
    ds = lib.GDALOpen(str(path).encode(), 0)
    try:
        lib.GDALGetMetadata(ds, None)  # loads the PAM sidecar, as gdalinfo and QGIS do
        names = lib.GDALGetRasterCategoryNames(lib.GDALGetRasterBand(ds, 1))
        out = []
        while names and names[len(out)]:
            out.append(names[len(out)].decode())
        return out
    finally:
        lib.GDALClose(ds)


def test_geotiffs_open_as_intended(tmp_path, small_field):
    f, post, _, _ = small_field
    k = post.model.n_classes
    g = f.grid
    inside = f.mask.reshape(g.shape)
    paths = write_map_rasters(post, f, tmp_path / "map.tif")
    assert [p.name for p in paths] == ["map.tif", "map.tif.aux.xml", "map_prob.tif", "map_northup.tif",
                                       "map_northup.tif.aux.xml", "map_prob_northup.tif"]
    assert all(p.exists() for p in paths)
    assert write_geotiff(post, f, tmp_path / "again.tif") == tmp_path / "again.tif"
    estimate = post.map().reshape(g.shape)

    with rasterio.open(paths[0]) as ds:
        assert ds.crs.to_epsg() == f.epsg and ds.transform == f.affine() and ds.transform.b != 0
        assert ds.count == 1 and ds.dtypes == ("uint8",) and ds.nodata == CLASS_NODATA
        assert ds.descriptions == ("mpm_class",)
        assert ds.tags(1)["CLASS_NAMES"] == ",".join(class_labels(k))
        band = ds.read(1)
        assert np.all(band[~inside] == CLASS_NODATA) and np.array_equal(band[inside], estimate[inside])
        cmap = ds.colormap(1)
        assert cmap[0] == (247, 252, 185, 255) and cmap[CLASS_NODATA][3] == 0  # nodata transparent
        assert len({cmap[v] for v in range(k)}) == k
        assert np.allclose(ds.xy(0, 0), f.centres_utm([0])[0], atol=1e-6)  # pixel (0, 0) is plot 0
        classes_tf = ds.transform
    assert gdal_category_names(paths[0]) == class_labels(k)

    with rasterio.open(paths[2]) as ds:
        assert ds.dtypes == ("float32",) * (k + 2) and ds.nodata == PROB_NODATA and ds.transform == classes_tf
        assert ds.descriptions == ("confidence", *[f"p_class_{j}" for j in range(k)], "observed")
        data = ds.read()
        assert np.all(data[:, ~inside] == PROB_NODATA)
        assert np.allclose(data[1:k + 1, inside].sum(axis=0), 1.0, atol=1e-5)
        assert np.allclose(data[0, inside], data[1:k + 1, inside].max(axis=0))
        assert np.array_equal(data[k + 1, inside] == 1, post.observed_mask.reshape(g.shape)[inside])
        probs = data

    # north-up copies: unrotated, and the pixel under every plot centre holds that plot's values
    centres = f.centres_utm()
    with rasterio.open(paths[3]) as nu, rasterio.open(paths[5]) as nup:
        for ds in (nu, nup):
            t = ds.transform
            assert t.b == 0 and t.d == 0 and t.a > 0 and t.e < 0 and ds.crs.to_epsg() == f.epsg
            assert t.a == pytest.approx(g.plot_size_m / 2)
        assert nu.dtypes == ("uint8",) and nu.nodata == CLASS_NODATA and nu.colormap(1)[0] == cmap[0]
        band, pband = nu.read(1), nup.read()
        rows, cols = rasterio.transform.rowcol(nu.transform, centres[:, 0], centres[:, 1])
        rows, cols = np.asarray(rows), np.asarray(cols)
        r, c = np.divmod(np.arange(g.n_plots), g.cols)
        assert np.array_equal(band[rows, cols], np.where(inside, estimate, CLASS_NODATA)[r, c])
        assert np.array_equal(pband[:, rows, cols], probs[:, r, c])
    assert gdal_category_names(paths[3]) == class_labels(k)


def test_class_colours_match_the_figures():
    from fieldscout import plotting
    from fieldscout.geo import export

    assert export._CLASS_COLOURS == plotting._CLASS_COLOURS
