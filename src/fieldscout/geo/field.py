"""Fields from GIS files: a boundary polygon in WGS84 becomes a plot grid in the field's UTM zone.

The grid is laid over the polygon's bounding box in a frame turned to the field's longest edge
(or to a given tillage bearing): columns run along that direction (the rows of the crop), rows
across it. Plots whose centre lies outside the polygon are masked out.
"""

from __future__ import annotations

import itertools
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .._io import read_text
from ..errors import InputError
from ..grid import FieldGrid

__all__ = ["GeoField", "load_field", "read_boundary", "utm_epsg"]

#: Largest grid accepted: 4 million plots (a 1,800 ha field at 3 m plots).
MAX_PLOTS = 4_000_000


def utm_epsg(lon: float, lat: float) -> int:
    """EPSG code of the UTM zone holding (lon, lat): 326zz north, 327zz south."""
    zone = math.floor((lon + 180.0) / 6.0) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


def _ring(coords, source: str) -> list[tuple[float, float]]:
    try:
        pts = [(float(p[0]), float(p[1])) for p in coords]
    except (TypeError, ValueError, IndexError):
        raise InputError(f"{source}: polygon coordinates must be [lon, lat] pairs") from None
    return pts


def _polygons_from_geojson(obj, source: str) -> list[list[list[tuple[float, float]]]]:
    kind = obj.get("type") if isinstance(obj, dict) else None
    if kind == "FeatureCollection":
        out = []
        for feat in obj.get("features") or []:
            out.extend(_polygons_from_geojson(feat, source))
        return out
    if kind == "Feature":
        return _polygons_from_geojson(obj.get("geometry") or {}, source)
    if kind == "Polygon":
        return [[_ring(r, source) for r in obj.get("coordinates") or []]]
    if kind == "MultiPolygon":
        return [[_ring(r, source) for r in poly] for poly in obj.get("coordinates") or []]
    raise InputError(f"{source}: no Polygon or MultiPolygon found (got {kind!r})")


def _polygons_from_kml(path: Path) -> list[list[list[tuple[float, float]]]]:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise InputError(f"{path}: not valid KML ({exc})") from None
    polys = []
    for poly in root.iter():
        if not poly.tag.endswith("Polygon"):
            continue
        rings = []
        for boundary in poly:
            name = boundary.tag.rsplit("}", 1)[-1]
            if name not in ("outerBoundaryIs", "innerBoundaryIs"):
                continue
            coords = next((e.text for e in boundary.iter() if e.tag.endswith("coordinates")), "") or ""
            ring = [tuple(float(v) for v in t.split(",")[:2]) for t in coords.split() if t.strip()]
            rings.append((name, ring))
        rings.sort(key=lambda r: r[0] != "outerBoundaryIs")
        if rings:
            polys.append([r for _, r in rings])
    if not polys:
        raise InputError(f"{path}: no Polygon in the KML")
    return polys


def _polygons_from_shapefile(path: Path) -> list[list[list[tuple[float, float]]]]:
    import shapefile

    try:
        reader = shapefile.Reader(str(path))
    except Exception as exc:  # pyshp raises its own exception types
        raise InputError(f"{path}: not a readable shapefile ({exc})") from None
    polys = []
    for shape in reader.shapes():
        if shape.shapeType not in (shapefile.POLYGON, shapefile.POLYGONZ, shapefile.POLYGONM):
            raise InputError(f"{path}: shapes must be polygons, got shape type {shape.shapeTypeName}")
        parts = [*shape.parts, len(shape.points)]
        rings = [[tuple(p[:2]) for p in shape.points[a:b]] for a, b in itertools.pairwise(parts)]
        polys.append(rings)
    if not polys:
        raise InputError(f"{path}: the shapefile holds no shape")
    return polys


def read_boundary(path: str | Path):
    """The field boundary of a GeoJSON, KML or shapefile as a shapely (Multi)Polygon in lon/lat,
    checked: on the globe, valid (not self-intersecting), of positive area."""
    from shapely.geometry import MultiPolygon, Polygon
    from shapely.validation import explain_validity

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    suffix = p.suffix.lower()
    if suffix in (".geojson", ".json"):
        try:
            obj = json.loads(read_text(p, "boundary file"))
        except json.JSONDecodeError as exc:
            raise InputError(f"{p}: not valid JSON ({exc})") from None
        raw = _polygons_from_geojson(obj, str(p))
    elif suffix == ".kml":
        raw = _polygons_from_kml(p)
    elif suffix == ".shp":
        raw = _polygons_from_shapefile(p)
    else:
        raise InputError(f"{p}: unknown boundary format {suffix!r}; use .geojson, .kml or .shp")
    polys = []
    for rings in raw:
        if not rings or len(rings[0]) < 4:
            raise InputError(f"{p}: a polygon needs a closed ring of at least 3 distinct points")
        for ring in rings:
            for lon, lat in ring:
                if not (-180 <= lon <= 180 and -90 <= lat <= 90):
                    raise InputError(f"{p}: coordinate ({lon}, {lat}) is off the globe; GeoJSON is [lon, lat]"
                                     " (RFC 7946): are longitude and latitude swapped, or is it projected?")
        polys.append(Polygon(rings[0], rings[1:]))
    geom = polys[0] if len(polys) == 1 else MultiPolygon(polys)
    if geom.area <= 0:  # before validity: a flat ring also "self-intersects"
        raise InputError(f"{p}: the boundary has zero area")
    if not geom.is_valid:
        raise InputError(f"{p}: invalid polygon ({explain_validity(geom)}); is the boundary self-intersecting?")
    return geom


@dataclass(frozen=True, eq=False)
class GeoField:
    """A plot grid laid over a real field.

    Attributes
    ----------
    grid : FieldGrid
    mask : ndarray of bool (N,)
        Plots whose centre is inside the boundary.
    epsg : int
        The UTM zone's EPSG code (all metric coordinates are in it).
    origin : (float, float)
        UTM easting/northing of the grid's outer corner at row 0, column 0.
    theta : float
        Direction of the columns axis (along the rows of plots), radians from east, counter-clockwise.
    boundary_lonlat, boundary_utm : shapely geometries
    source : str
    """

    grid: FieldGrid
    mask: NDArray[np.bool_]
    epsg: int
    origin: tuple[float, float]
    theta: float
    boundary_lonlat: object
    boundary_utm: object
    source: str = ""

    @property
    def axes(self) -> tuple[NDArray, NDArray]:
        """Unit vectors in UTM of increasing column (along rows) and increasing row (across)."""
        eu = np.array([math.cos(self.theta), math.sin(self.theta)])
        ev = np.array([math.sin(self.theta), -math.cos(self.theta)])
        return eu, ev

    def local_to_utm(self, u: NDArray, v: NDArray) -> NDArray:
        """UTM (E, N) of local grid coordinates (metres along columns, along rows)."""
        eu, ev = self.axes
        return np.asarray(self.origin) + np.multiply.outer(u, eu) + np.multiply.outer(v, ev)

    def centres_utm(self, plots: NDArray | None = None) -> NDArray:
        """UTM (E, N) of plot centres, shape (n, 2)."""
        xy = self.grid.centres_m(plots)
        return self.local_to_utm(xy[:, 0], xy[:, 1])

    def to_lonlat(self, en: NDArray) -> NDArray:
        """WGS84 (lon, lat) of UTM (E, N) points, shape (n, 2)."""
        from pyproj import Transformer

        t = Transformer.from_crs(self.epsg, 4326, always_xy=True)
        lon, lat = t.transform(np.asarray(en)[:, 0], np.asarray(en)[:, 1])
        return np.stack([lon, lat], axis=1)

    def centres_lonlat(self, plots: NDArray | None = None) -> NDArray:
        return self.to_lonlat(self.centres_utm(plots))

    def plot_corners_utm(self) -> NDArray:
        """UTM corners of every plot, shape (N, 5, 2), closed rings."""
        s = self.grid.plot_size_m
        r, c = np.divmod(np.arange(self.grid.n_plots), self.grid.cols)
        du = np.array([0, 1, 1, 0, 0]) * s
        dv = np.array([0, 0, 1, 1, 0]) * s
        u = c[:, None] * s + du[None, :]
        v = r[:, None] * s + dv[None, :]
        return self.local_to_utm(u, v)

    def affine(self):
        """The raster transform (pixel column, row) -> UTM (E, N), rotation included."""
        from rasterio.transform import Affine

        eu, ev = self.axes
        s = self.grid.plot_size_m
        return Affine(eu[0] * s, ev[0] * s, self.origin[0], eu[1] * s, ev[1] * s, self.origin[1])


def _longest_edge_theta(poly) -> float:
    ring = np.asarray(poly.exterior.coords if hasattr(poly, "exterior") else
                      max(poly.geoms, key=lambda g: g.area).exterior.coords)
    d = np.diff(ring, axis=0)
    k = int(np.argmax(np.hypot(d[:, 0], d[:, 1])))
    theta = math.atan2(d[k, 1], d[k, 0])
    return theta % math.pi  # a direction, not an orientation


def load_field(path: str | Path, plot_size_m: float = 3.0, bearing_deg: float | None = None) -> GeoField:
    """Read a field boundary and lay the plot grid over it.

    Parameters
    ----------
    path : GeoJSON (Polygon, MultiPolygon, Feature, FeatureCollection; RFC 7946 lon, lat), KML, or .shp
    plot_size_m : side of a plot
    bearing_deg : tillage direction, degrees clockwise from north; default: the longest edge

    Raises
    ------
    InputError
        Naming the file and the fault.
    """
    import shapely
    from pyproj import Transformer

    if not (isinstance(plot_size_m, int | float) and plot_size_m > 0):
        raise InputError(f"plot_size_m must be positive, got {plot_size_m!r}")
    lonlat = read_boundary(path)
    c = lonlat.centroid
    epsg = utm_epsg(c.x, c.y)  # one zone for the whole field, from its centroid
    fwd = Transformer.from_crs(4326, epsg, always_xy=True)
    utm = shapely.transform(lonlat, lambda xy: np.column_stack(fwd.transform(xy[:, 0], xy[:, 1])))
    if bearing_deg is None:
        theta = _longest_edge_theta(utm)
    else:
        b = math.radians(float(bearing_deg))
        theta = math.atan2(math.cos(b), math.sin(b)) % math.pi
    eu = np.array([math.cos(theta), math.sin(theta)])
    ev = np.array([math.sin(theta), -math.cos(theta)])
    pts = np.asarray(utm.exterior.coords if hasattr(utm, "exterior") else
                     np.concatenate([np.asarray(g.exterior.coords) for g in utm.geoms]))
    u, v = pts @ eu, pts @ ev
    cols = max(1, math.ceil((u.max() - u.min()) / plot_size_m - 1e-9))
    rows = max(1, math.ceil((v.max() - v.min()) / plot_size_m - 1e-9))
    if rows * cols > MAX_PLOTS:
        raise InputError(f"{path}: a {rows} x {cols} grid of {plot_size_m} m plots is too large "
                         f"(at most {MAX_PLOTS:,} plots); use larger plots")
    origin = tuple(u.min() * eu + v.min() * ev)
    grid = FieldGrid(rows, cols, plot_size_m)
    field = GeoField(grid, np.ones(grid.n_plots, bool), epsg, origin, theta, lonlat, utm, str(path))
    centres = field.centres_utm()
    mask = shapely.contains_xy(utm, centres[:, 0], centres[:, 1])
    if not mask.any():
        raise InputError(f"{path}: the field is smaller than one {plot_size_m} m plot")
    return GeoField(grid, mask, epsg, origin, theta, lonlat, utm, str(path))
