"""Boundaries through GDAL/OGR in their own CRS, and every bad file as one clear line."""

import json
import logging
import struct
import zipfile

import numpy as np
import pytest
import shapely
from pyproj import Transformer
from shapely.geometry import Point, Polygon

from fieldscout.errors import InputError
from fieldscout.geo import load_field, read_boundary

from .conftest import RING, write_json

pyogrio = pytest.importorskip("pyogrio")
from pyogrio.raw import write as ogr_write  # noqa: E402

LAMBERT93 = "EPSG:2154"


def lambert(geom):
    t = Transformer.from_crs(4326, LAMBERT93, always_xy=True)
    return shapely.transform(geom, lambda xy: np.column_stack(t.transform(xy[:, 0], xy[:, 1])))


def ogr(path, geoms, crs, driver, layer=None, append=False, geometry_type="Polygon"):
    wkb = np.array([shapely.to_wkb(g) for g in geoms], dtype=object)
    ogr_write(str(path), wkb, [], [], layer=layer, driver=driver, geometry_type=geometry_type, crs=crs,
              append=append)
    return path


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("ref")
    return load_field(write_json(d / "f.geojson", {"type": "Polygon", "coordinates": [RING]}))


def same_grid(f, ref):
    assert f.epsg == ref.epsg and f.grid.shape == ref.grid.shape
    assert np.array_equal(f.mask, ref.mask)
    assert np.allclose(f.origin, ref.origin, atol=1e-3)  # metres: a millimetre
    assert f.theta == pytest.approx(ref.theta, abs=1e-9)
    # same vertices, up to ring start and winding (a shapefile stores outer rings clockwise)
    assert f.boundary_lonlat.normalize().equals_exact(ref.boundary_lonlat.normalize(), 1e-9)


def test_lambert93_shapefile_geopackage_flatgeobuf_match_wgs84(tmp_path, reference, caplog):
    field93 = lambert(Polygon(RING))
    shp = ogr(tmp_path / "f93.shp", [field93], LAMBERT93, "ESRI Shapefile")
    assert (tmp_path / "f93.prj").exists()
    # a GeoPackage as QGIS writes many: a point layer first, the field second
    gpkg = ogr(tmp_path / "f.gpkg", [lambert(Point(1.4502, 43.6003))], LAMBERT93, "GPKG", layer="pins",
               geometry_type="Point")
    ogr(gpkg, [field93], LAMBERT93, "GPKG", layer="field", append=True)
    fgb = ogr(tmp_path / "f.fgb", [field93], LAMBERT93, "FlatGeobuf")
    legacy = write_json(tmp_path / "f93.geojson", {
        "type": "FeatureCollection", "crs": {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::2154"}},
        "features": [{"type": "Feature", "properties": {}, "geometry": shapely.geometry.mapping(field93)}]})
    for path in (shp, gpkg, fgb, legacy):
        f = load_field(path)
        assert f.source_crs == LAMBERT93
        same_grid(f, reference)


def test_kmz_and_a_pin_beside_the_polygon(tmp_path, reference, caplog):
    coords = " ".join(f"{lon},{lat},0" for lon, lat in RING)
    kml = ('<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
           "<Placemark><name>gate</name><Point><coordinates>1.4502,43.6003,0</coordinates></Point></Placemark>"
           f"<Placemark><Polygon><outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing>"
           "</outerBoundaryIs></Polygon></Placemark></Document></kml>")
    with zipfile.ZipFile(tmp_path / "f.kmz", "w") as z:
        z.writestr("doc.kml", kml)
    with caplog.at_level(logging.WARNING, logger="fieldscout.geo.field"):
        same_grid(load_field(tmp_path / "f.kmz"), reference)
    assert "ignoring Point" in caplog.text


def test_layers_are_chosen_first_polygon_or_by_name(tmp_path, caplog):
    big = Polygon(RING)
    small = shapely.affinity.scale(big, 0.5, 0.5)
    gpkg = ogr(tmp_path / "two.gpkg", [big], "EPSG:4326", "GPKG", layer="north")
    ogr(gpkg, [small], "EPSG:4326", "GPKG", layer="south", append=True)
    with caplog.at_level(logging.WARNING, logger="fieldscout.geo.field"):
        assert read_boundary(gpkg).equals(big)
    assert "pass layer=" in caplog.text and "south" in caplog.text
    assert read_boundary(gpkg, layer="south").equals(small)
    assert read_boundary(gpkg, layer=1).equals(small)
    with pytest.raises(InputError, match=r"no layer 'east'; layers: north, south"):
        read_boundary(gpkg, layer="east")


def test_crs_override_and_missing_prj(tmp_path, reference):
    shp = ogr(tmp_path / "f.shp", [lambert(Polygon(RING))], LAMBERT93, "ESRI Shapefile")
    (tmp_path / "f.prj").unlink()
    with pytest.raises(InputError, match=r"unknown CRS \(no \.prj beside the \.shp\)"):
        load_field(shp)
    same_grid(load_field(shp, crs=LAMBERT93), reference)
    same_grid(load_field(shp, crs=2154), reference)


def one_line(exc_info, path):
    msg = str(exc_info.value)
    assert "\n" not in msg and str(path) in msg, msg
    return msg


def kml_with(coords):
    return ('<?xml version="1.0"?><kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon>'
            f"<outerBoundaryIs><LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>"
            "</Polygon></Placemark></kml>")


BAD_TEXT = {
    "coords5.geojson": (json.dumps({"type": "Polygon", "coordinates": 5}), "not a readable GeoJSON"),
    "coords5_feature.geojson": (json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": 5}}]}),
        "feature 0 of layer .* has no usable geometry"),
    "strings.geojson": (json.dumps({"type": "Polygon", "coordinates": [[["a", "b"], [1, 2], [3, 4], ["a", "b"]]]}),
                        "invalid 'y' coordinate"),
    "deep.geojson": ('{"type": "Polygon", "coordinates": ' + "[" * 5000 + "]" * 5000 + "}", "nest(ed|ing) too deep"),
    "deep_collection.geojson": ('{"type": "FeatureCollection", "features": [' + '{"a": [' * 3000 + "1" +
                                "]}" * 3000 + "]}", "not a readable GeoJSON"),
    "garbage.geojson": ("{not json", r"not valid JSON \(Expecting property name"),
    "deep_list.geojson": ("[" * 100_000 + "]" * 100_000, "nest(ed|ing) too deep"),  # RecursionError
    "binary.geojson": ("\x00\x01\x02", "not valid JSON|not a readable GeoJSON"),
    "abc.kml": (kml_with("1.45,43.6,0 abc,def,0 1.4507,43.6008,0 1.45,43.6,0"),
                "malformed KML coordinate 'abc,def,0'"),
    "spaces.kml": (kml_with("1.45,43.6,0 1.451 43.6003 1.4507,43.6008,0 1.45,43.6,0"),
                   "malformed KML coordinate '1.451'"),
    "truncated.kml": (kml_with("1.45,43.6,0 1.451,43.6003,0")[:120], "not valid KML"),
    "empty.gpkg": ("", "not a readable GeoPackage"),
    "field.csv": ("x,y\n1,2\n", "unknown boundary format"),
}


@pytest.mark.parametrize("name", sorted(BAD_TEXT))
def test_bad_text_files_are_one_line_errors(tmp_path, name):
    text, needle = BAD_TEXT[name]
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(InputError, match=needle) as exc:
        load_field(p)
    one_line(exc, p)


def corrupt_shapefile(tmp_path, offset, value, fmt="<i"):
    """A one-record polygon shapefile with ``value`` packed at byte ``offset`` of the .shp
    (record header at 100; then shape type 108, bbox, numParts 144, numPoints 148, parts,
    points from 156)."""
    p = ogr(tmp_path / "c.shp", [Polygon(RING)], "EPSG:4326", "ESRI Shapefile")
    data = bytearray(p.read_bytes())
    data[offset:offset + struct.calcsize(fmt)] = struct.pack(fmt, value)
    p.write_bytes(bytes(data))
    return p


@pytest.mark.parametrize(("offset", "value", "fmt", "needle"), [
    (148, 10**6, "<i", "no usable geometry"),   # numPoints past the record
    (144, 10**6, "<i", "no usable geometry"),   # numParts past the record
    (108, 77, "<i", "no usable geometry"),      # an unknown shape type
    (156, float("nan"), "<d", "invalid geometry.*closed"),  # a NaN vertex
])
def test_corrupt_shapefile_records_are_named(tmp_path, offset, value, fmt, needle):
    p = corrupt_shapefile(tmp_path, offset, value, fmt)
    with pytest.raises(InputError, match=needle) as exc:
        load_field(p)
    one_line(exc, p)


def test_truncated_shapefile_is_named(tmp_path):
    p = ogr(tmp_path / "t.shp", [Polygon(RING)], "EPSG:4326", "ESRI Shapefile")
    p.write_bytes(p.read_bytes()[:130])
    with pytest.raises(InputError) as exc:
        load_field(p)
    one_line(exc, p)


def test_wrong_or_garbage_crs_is_named(tmp_path):
    # lon/lat numbers labelled Lambert-93: metres off the French grid origin, in the ocean
    p = ogr(tmp_path / "w.shp", [Polygon(RING)], LAMBERT93, "ESRI Shapefile")
    with pytest.raises(InputError, match="outside the area of use of RGF93 v1 / Lambert-93") as exc:
        load_field(p)
    one_line(exc, p)
    (tmp_path / "w.prj").write_text("GARBAGE")
    with pytest.raises(InputError, match="unknown CRS") as exc:
        load_field(p)
    one_line(exc, p)
    with pytest.raises(InputError, match="unknown CRS 'EPSG:999999'"):
        load_field(p, crs="EPSG:999999")


def test_missing_file_and_non_polygon_layers(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        load_field(tmp_path / "nope.gpkg")
    p = ogr(tmp_path / "pins.gpkg", [Point(1.45, 43.6)], "EPSG:4326", "GPKG", layer="pins", geometry_type="Point")
    with pytest.raises(InputError, match=r"no Polygon or MultiPolygon found \(got Point\)"):
        load_field(p)


def test_adjacent_parcels_make_one_field(tmp_path):
    west = Polygon([(1.450, 43.600), (1.451, 43.600), (1.451, 43.601), (1.450, 43.601)])
    east = Polygon([(1.451, 43.600), (1.452, 43.600), (1.452, 43.601), (1.451, 43.601)])
    p = ogr(tmp_path / "parcels.gpkg", [west, east], "EPSG:4326", "GPKG")
    merged = read_boundary(p)
    assert merged.geom_type == "Polygon" and merged.area == pytest.approx(west.area + east.area)


def test_parcels_far_apart_are_mapped_as_one_field_with_a_warning(tmp_path, caplog):
    """Two parcels ~650 m apart make one grid over both and a flight across the gap: said, not
    silent; parcels a track's width apart are not warned about."""
    west = Polygon([(1.450, 43.600), (1.451, 43.600), (1.451, 43.601), (1.450, 43.601)])
    far = Polygon([(1.460, 43.600), (1.461, 43.600), (1.461, 43.601), (1.460, 43.601)])
    near = Polygon([(1.4512, 43.600), (1.4522, 43.600), (1.4522, 43.601), (1.4512, 43.601)])  # ~16 m
    with caplog.at_level(logging.WARNING, logger="fieldscout.geo.field"):
        field = load_field(ogr(tmp_path / "far.gpkg", [west, far], "EPSG:4326", "GPKG"), plot_size_m=5.0)
    assert "2 parcels lie in 2 groups more than 30 m apart" in caplog.text and "mapped as one field" in caplog.text
    assert 0 < field.mask.mean() < 0.3  # one grid over both, most of it outside the parcels
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="fieldscout.geo.field"):
        load_field(ogr(tmp_path / "near.gpkg", [west, near], "EPSG:4326", "GPKG"), plot_size_m=5.0)
    assert "parcels lie" not in caplog.text
    # two pairs of parcels a track apart, the pairs ~650 m apart: each parcel has a near neighbour
    far_near = Polygon([(1.4612, 43.600), (1.4622, 43.600), (1.4622, 43.601), (1.4612, 43.601)])
    with caplog.at_level(logging.WARNING, logger="fieldscout.geo.field"):
        load_field(ogr(tmp_path / "pairs.gpkg", [west, near, far, far_near], "EPSG:4326", "GPKG"), plot_size_m=5.0)
    assert "4 parcels lie in 2 groups" in caplog.text
