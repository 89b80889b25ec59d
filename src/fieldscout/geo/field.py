"""Fields from GIS files: a boundary polygon, in whatever CRS its file declares, becomes a plot
grid in the field's UTM zone.

Boundaries are read through GDAL/OGR (pyogrio): GeoJSON, KML/KMZ, shapefile (with its ``.prj``),
GeoPackage and FlatGeobuf, and reprojected with pyproj. The grid is laid over the polygon's
bounding box in a frame turned to the field's longest edge (or to a given tillage bearing):
columns run along that direction (the rows of the crop), rows across it. A plot's length runs
along that direction (from one column to the next), its width across it (from one row to the
next); see :mod:`fieldscout.grid`. Plots whose centre lies outside the polygon are masked out.
Columns are numbered from the west for rows near east-west and from the south for rows near
north-south (the cut between the two ways of a row lies on the diagonal, 135° / 315°); of a square
field's equally long sides, the one nearest east-west gives the rows.
"""

from __future__ import annotations

import functools
import json
import logging
import math
import warnings
import xml.etree.ElementTree as ET
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._io import read_text
from ..errors import InputError
from ..grid import FieldGrid

if TYPE_CHECKING:
    from shapely.geometry.base import BaseGeometry

__all__ = ["BOUNDARY_FORMATS", "GeoField", "geodesic_m", "load_field", "read_boundary", "utm_epsg"]

log = logging.getLogger(__name__)

#: Largest grid accepted: 4 million plots (a 1,800 ha field at 3 m plots).
MAX_PLOTS = 4_000_000

#: Boundary file suffixes and the GDAL/OGR format each is read as.
BOUNDARY_FORMATS: dict[str, str] = {
    ".geojson": "GeoJSON", ".json": "GeoJSON", ".kml": "KML", ".kmz": "KML", ".shp": "ESRI Shapefile",
    ".gpkg": "GeoPackage", ".fgb": "FlatGeobuf",
}

# Layers whose declared geometry type cannot hold a polygon are not read when looking for one.
_NOT_POLYGONAL = ("Point", "MultiPoint", "LineString", "MultiLineString", "None")


def utm_epsg(lon: float, lat: float) -> int:
    """EPSG code of the UTM zone holding (lon, lat): 326zz north, 327zz south."""
    zone = math.floor((lon + 180.0) / 6.0) % 60 + 1
    return (32600 if lat >= 0 else 32700) + zone


@functools.cache
def _geod():
    from pyproj import Geod

    return Geod(ellps="WGS84")


def geodesic_m(lat1: ArrayLike, lon1: ArrayLike, lat2: ArrayLike, lon2: ArrayLike) -> float | NDArray[np.float64]:
    """Distance on the WGS84 ellipsoid between two positions (degrees), in metres.

    Uses :meth:`pyproj.Geod.inv` (Karney's geodesic algorithm, accurate to nanometres); arrays
    broadcast and give an array, scalars give a float.

    Examples
    --------
    >>> round(geodesic_m(43.6, 1.45, 43.6, 1.46), 3)   # 0.01 degree of longitude at 43.6 N
    807.431
    """
    a = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (lat1, lon1, lat2, lon2)))
    _, _, dist = _geod().inv(a[1], a[0], a[3], a[2])
    dist = np.asarray(dist, dtype=np.float64)
    return float(dist) if dist.ndim == 0 else dist


def _gdal_message(exc: BaseException | None, caught: list) -> str:
    """One line from a pyogrio exception and the GDAL warnings raised while reading."""
    # GDAL's advice on naming a driver explicitly does not apply to a file we chose the format of
    parts = [str(exc).split("; It might help")[0]] if exc is not None else []
    parts += [str(w.message) for w in caught]
    text = "; ".join(" ".join(p.split()) for p in parts if p.strip())
    return text[:300] + ("..." if len(text) > 300 else "")


def _check_kml_coordinates(path: Path) -> None:
    """GDAL reads a non-numeric KML coordinate as 0 without complaint: check every tuple first."""
    try:
        if path.suffix.lower() == ".kmz":
            with zipfile.ZipFile(path) as z:
                name = next((n for n in z.namelist() if n.lower().endswith(".kml")), None)
                if name is None:
                    raise InputError(f"{path}: the KMZ archive holds no .kml document")
                root = ET.fromstring(z.read(name))
        else:
            root = ET.parse(path).getroot()
    except (ET.ParseError, zipfile.BadZipFile, zlib.error, OSError) as exc:
        raise InputError(f"{path}: not valid KML ({' '.join(str(exc).split())})") from None
    for el in root.iter():
        if not el.tag.endswith("coordinates"):
            continue
        for token in (el.text or "").split():
            parts = token.split(",")
            try:
                ok = len(parts) in (2, 3) and all(math.isfinite(float(v)) for v in parts)
            except ValueError:
                ok = False
            if not ok:
                shown = token if len(token) <= 40 else token[:40] + "..."
                raise InputError(f"{path}: malformed KML coordinate {shown!r}; expected lon,lat[,alt]")


def _explain_json(path: Path) -> None:
    """GDAL only says it does not recognise a broken GeoJSON file; Python's parser says where it
    breaks (a nesting too deep for it is a RecursionError, reported the same way)."""
    try:
        json.loads(read_text(path, "boundary file"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
    except RecursionError:
        raise InputError(f"{path}: not a readable GeoJSON file (JSON nested too deeply)") from None


def _polygonal_parts(geom) -> list:
    """The Polygons in a geometry (a MultiPolygon's parts, a GeometryCollection's polygonal members)."""
    kind = geom.geom_type
    if kind == "Polygon":
        return [geom]
    if kind in ("MultiPolygon", "GeometryCollection"):
        return [p for g in geom.geoms for p in _polygonal_parts(g)]
    return []


def _read_source(p: Path, layer: str | int | None):
    """(list of shapely Polygons in the file's coordinates, the file's CRS string or None)."""
    import pyogrio
    import shapely
    from pyogrio import raw

    fmt = BOUNDARY_FORMATS[p.suffix.lower()]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            layers = pyogrio.list_layers(str(p))
        except (RuntimeError, OSError, ValueError) as exc:
            if fmt == "GeoJSON":
                _explain_json(p)
            raise InputError(f"{p}: not a readable {fmt} file ({_gdal_message(exc, caught)})") from None
    names = [str(n) for n, _ in layers]
    kinds = {str(n): str(t) for n, t in layers}
    if not names:
        raise InputError(f"{p}: the file holds no layer")
    if layer is None:
        candidates = [n for n in names if not kinds[n].startswith(_NOT_POLYGONAL)]
    elif isinstance(layer, int) and not isinstance(layer, bool):
        if not 0 <= layer < len(names):
            raise InputError(f"{p}: no layer {layer}; it has {len(names)}: {', '.join(names)}")
        candidates = [names[layer]]
    elif str(layer) in names:
        candidates = [str(layer)]
    else:
        raise InputError(f"{p}: no layer {layer!r}; layers: {', '.join(names)}")

    seen = sorted({kinds[n] for n in names})
    for name in candidates:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                meta, _, wkb, _ = raw.read(str(p), layer=name, columns=[], force_2d=True)
            except (RuntimeError, OSError, ValueError) as exc:
                raise InputError(f"{p}: not a readable {fmt} file ({_gdal_message(exc, caught)})") from None
        polys, others = [], set()
        for i, blob in enumerate(wkb):
            try:
                geom = None if blob is None else shapely.from_wkb(blob)
            except shapely.errors.GEOSException as exc:  # e.g. a NaN vertex leaves a ring unclosed
                raise InputError(f"{p}: feature {i} of layer {name!r} has an invalid geometry "
                                 f"({' '.join(str(exc).split())})") from None
            if geom is None or geom.is_empty:
                # GDAL drops a corrupt shapefile record or bad GeoJSON coordinates to a null
                # geometry, with at most a warning: a boundary with a hole in it is not usable
                why = _gdal_message(None, caught)
                raise InputError(f"{p}: feature {i} of layer {name!r} has no usable geometry (corrupt record or "
                                 f"invalid coordinates{': ' + why if why else ''})")
            parts = _polygonal_parts(geom)
            if parts:
                polys += parts
            else:
                others.add(geom.geom_type)
        if polys:
            for w in caught:  # GDAL read it, but said something (e.g. it closed an open ring)
                log.warning("%s: GDAL: %s", p, " ".join(str(w.message).split()))
            if others:
                log.warning("%s: layer %r: ignoring %s features beside the polygons", p, name,
                            ", ".join(sorted(others)))
            rest = [n for n in candidates if n != name]
            if rest:
                log.warning("%s: using layer %r; the file has other layers (%s): pass layer= to choose",
                            p, name, ", ".join(rest))
            return polys, meta.get("crs")
        seen = sorted(others) or seen
    raise InputError(f"{p}: no Polygon or MultiPolygon found (got {', '.join(seen) or 'nothing'})")


def _transformer(src, dst):
    from pyproj import Transformer

    return Transformer.from_crs(src, dst, always_xy=True)


def _project(geom, transformer):
    import shapely

    return shapely.transform(geom, lambda xy: np.column_stack(transformer.transform(xy[:, 0], xy[:, 1])))


def _read_checked(path: str | Path, layer: str | int | None, crs):
    """(geometry in its own CRS, that pyproj CRS, geometry in lon/lat), every check done."""
    import shapely
    from pyproj import CRS
    from pyproj.exceptions import CRSError
    from shapely.geometry import MultiPolygon
    from shapely.validation import explain_validity

    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    suffix = p.suffix.lower()
    if suffix not in BOUNDARY_FORMATS:
        raise InputError(f"{p}: unknown boundary format {suffix!r}; use {', '.join(sorted(BOUNDARY_FORMATS))}")
    if suffix in (".kml", ".kmz"):
        _check_kml_coordinates(p)
    polys, declared = _read_source(p, layer)

    given = crs if crs is not None else declared
    if given is None:
        hint = " (no .prj beside the .shp)" if suffix == ".shp" and not p.with_suffix(".prj").exists() else ""
        raise InputError(f"{p}: unknown CRS{hint}; give the boundary's CRS, e.g. crs='EPSG:4326'")
    try:
        src = CRS.from_user_input(given)
    except CRSError as exc:
        raise InputError(f"{p}: unknown CRS {str(given)[:60]!r} ({' '.join(str(exc).split())[:120]})") from None

    geom = polys[0] if len(polys) == 1 else MultiPolygon(polys)
    xy = shapely.get_coordinates(geom)
    if any(len(poly.exterior.coords) < 4 for poly in polys):
        raise InputError(f"{p}: a polygon needs a closed ring of at least 3 distinct points")
    if not np.isfinite(xy).all():
        raise InputError(f"{p}: the boundary has a non-finite coordinate (NaN or infinity)")
    if src.is_geographic:
        bad = (np.abs(xy[:, 0]) > 180) | (np.abs(xy[:, 1]) > 90)
        if bad.any():
            lon, lat = xy[np.flatnonzero(bad)[0]]
            raise InputError(f"{p}: coordinate ({lon}, {lat}) is off the globe; GeoJSON is [lon, lat]"
                             " (RFC 7946): are longitude and latitude swapped, or is it projected?")
    if geom.area <= 0:  # before validity: a flat ring also "self-intersects"
        if shapely.make_valid(geom).area > 0:  # a symmetric bow-tie: its two lobes cancel out
            raise InputError(f"{p}: invalid polygon ({explain_validity(geom)}); the boundary crosses itself")
        raise InputError(f"{p}: the boundary has zero area")
    if not geom.is_valid and len(polys) > 1 and all(poly.is_valid for poly in polys):
        # adjacent parcels sharing an edge (or overlapping) make an invalid MultiPolygon: one field
        geom = shapely.union_all(polys)
    if not geom.is_valid:
        raise InputError(f"{p}: invalid polygon ({explain_validity(geom)}); is the boundary self-intersecting?")
    lonlat = geom if src.to_epsg() == 4326 else _project(geom, _transformer(src, 4326))
    ll = shapely.get_coordinates(lonlat)
    if not (np.isfinite(ll).all() and (np.abs(ll[:, 0]) <= 180).all() and (np.abs(ll[:, 1]) <= 90).all()):
        raise InputError(f"{p}: the boundary cannot be placed on the globe from {src.name}; is the CRS right?")
    area = src.area_of_use
    if area is not None:  # a wrong .prj puts the field somewhere absurd: catch it here, not in the air
        west, south, east, north = lonlat.bounds
        pad = 1.0
        if west < area.west - pad or east > area.east + pad or south < area.south - pad or north > area.north + pad:
            raise InputError(f"{p}: the boundary falls at lon {west:.3f}..{east:.3f}, lat {south:.3f}..{north:.3f}, "
                             f"outside the area of use of {src.name} ({area.name}); is the CRS right?")
    return geom, src, lonlat


def read_boundary(path: str | Path, *, layer: str | int | None = None, crs: str | int | None = None):
    """The field boundary of a GIS file as a shapely (Multi)Polygon in WGS84 lon/lat, checked.

    Parameters
    ----------
    path : str or Path
        GeoJSON (RFC 7946 lon/lat, or a legacy ``crs`` member), KML or KMZ, shapefile (its
        ``.prj`` gives the CRS), GeoPackage or FlatGeobuf. All polygons of the chosen layer form
        the boundary (adjacent parcels are merged); points and lines beside them are ignored
        (with a logged warning).
    layer : str or int, optional
        The layer to read; default the first layer that holds a polygon.
    crs : str or int, optional
        The boundary's CRS (e.g. ``"EPSG:2154"``), overriding what the file declares; needed for a
        shapefile without ``.prj``.

    Raises
    ------
    InputError
        One line naming the file and the fault: missing or unreadable file, unknown format,
        unknown CRS, no such layer, no polygon, a corrupt record or malformed coordinates, a
        position off the globe (swapped lon/lat) or outside the CRS's area of use, zero area,
        self-intersection.
    """
    return _read_checked(path, layer, crs)[2]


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
        The boundary file.
    source_crs : str
        The CRS the boundary file was in (e.g. ``"EPSG:2154"``).
    """

    grid: FieldGrid
    mask: NDArray[np.bool_]
    epsg: int
    origin: tuple[float, float]
    theta: float
    boundary_lonlat: BaseGeometry
    boundary_utm: BaseGeometry
    source: str = ""
    source_crs: str = "EPSG:4326"

    @property
    def rows_bearing_deg(self) -> float:
        """Compass bearing of the rows (the grid's x axis) from true north at the field's centre,
        degrees in [0, 180) (UTM's grid north is off true north by up to ~3° at a zone's edge)."""
        c = self.boundary_utm.centroid
        (lon0, lat0), (lon1, lat1) = self.to_lonlat(np.array([[c.x, c.y], [c.x, c.y] + 10.0 * self.axes[0]]))
        azimuth = _geod().inv(lon0, lat0, lon1, lat1)[0]
        return float(azimuth % 180.0)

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

    def centres_utm(self, plots: ArrayLike | None = None) -> NDArray:
        """UTM (E, N) of plot centres, shape (n, 2)."""
        xy = self.grid.centres_m(plots)
        return self.local_to_utm(xy[:, 0], xy[:, 1])

    def to_lonlat(self, en: NDArray) -> NDArray:
        """WGS84 (lon, lat) of UTM (E, N) points, shape (n, 2)."""
        from pyproj import Transformer

        t = Transformer.from_crs(self.epsg, 4326, always_xy=True)
        lon, lat = t.transform(np.asarray(en)[:, 0], np.asarray(en)[:, 1])
        return np.stack([lon, lat], axis=1)

    def centres_lonlat(self, plots: ArrayLike | None = None) -> NDArray:
        return self.to_lonlat(self.centres_utm(plots))

    def plot_corners_utm(self) -> NDArray:
        """UTM corners of every plot, shape (N, 5, 2), closed rings (``plot_length_m`` along the
        columns axis, ``plot_width_m`` along the rows axis)."""
        su, sv = self.grid.spacing_m
        r, c = np.divmod(np.arange(self.grid.n_plots), self.grid.cols)
        du = np.array([0, 1, 1, 0, 0]) * su
        dv = np.array([0, 0, 1, 1, 0]) * sv
        u = c[:, None] * su + du[None, :]
        v = r[:, None] * sv + dv[None, :]
        return self.local_to_utm(u, v)

    def affine(self):
        """The raster transform (pixel column, row) -> UTM (E, N), rotation included."""
        from rasterio.transform import Affine

        eu, ev = self.axes
        su, sv = self.grid.spacing_m  # a pixel is a plot: its length along a row of pixels
        return Affine(eu[0] * su, ev[0] * sv, self.origin[0], eu[1] * su, ev[1] * sv, self.origin[1])


#: edges within this share of the longest are taken as equally long (a square field's sides)
EDGE_TIE_SHARE = 0.01


def _grid_theta(theta: float) -> float:
    """The rows' direction as the grid's x axis, in [-45°, 135°) from east: a row runs either way,
    and the cut between the two ways lies on a diagonal, so that rows close to east-west always
    number their columns from the west and rows close to north-south from the south (a cut at
    east-west would turn the whole grid, and its launch corner, for a tenth of a degree)."""
    return (theta + math.pi / 4) % math.pi - math.pi / 4


def _utm_angle_of_bearing(bearing_deg: float, lon: float, lat: float, epsg: int) -> float:
    """The angle from UTM's grid east (counterclockwise) of a compass bearing from true north at
    (lon, lat): a short step along the bearing, projected."""
    lon1, lat1, _ = _geod().fwd(lon, lat, bearing_deg, 10.0)
    (x0, x1), (y0, y1) = _transformer(4326, epsg).transform([lon, lon1], [lat, lat1])
    return math.atan2(y1 - y0, x1 - x0)


def _longest_edge_theta(poly) -> float:
    ring = np.asarray(poly.exterior.coords if hasattr(poly, "exterior") else
                      max(poly.geoms, key=lambda g: g.area).exterior.coords)
    d = np.diff(ring, axis=0)
    length = np.hypot(d[:, 0], d[:, 1])
    thetas = (np.arctan2(d[:, 1], d[:, 0]) + math.pi / 4) % math.pi - math.pi / 4  # as _grid_theta
    # of the sides equally long (a square), the one nearest east-west: not the one a surveyor's
    # rounding happened to make a millimetre longer
    ties = np.flatnonzero(length >= (1.0 - EDGE_TIE_SHARE) * length.max())
    return float(thetas[ties[np.argmin(np.abs(thetas[ties]))]])


def load_field(path: str | Path, plot_size_m: float = 3.0, bearing_deg: float | None = None, *,
               layer: str | int | None = None, crs: str | int | None = None,
               plot_length_m: float | None = None) -> GeoField:
    """Read a field boundary and lay the plot grid over it.

    Parameters
    ----------
    path : str or Path
        A boundary file, as for :func:`read_boundary` (GeoJSON, KML/KMZ, shapefile with ``.prj``,
        GeoPackage, FlatGeobuf), in any CRS that pyproj knows.
    plot_size_m : float
        Side of a plot; with ``plot_length_m``, its width (across the tillage direction).
    plot_length_m : float, optional
        A plot's length along the tillage direction (from one column to the next); default
        ``plot_size_m`` (square plots).
    bearing_deg : float, optional
        Tillage direction, degrees clockwise from true north at the field's centre (a compass
        bearing, not UTM's grid north); default: the longest edge.
    layer, crs
        As for :func:`read_boundary`.

    Returns
    -------
    GeoField
        In the UTM zone of the boundary's centroid; the boundary is projected straight from its
        own CRS to that zone.

    Raises
    ------
    InputError
        Naming the file and the fault.
    """
    import shapely

    if not (isinstance(plot_size_m, int | float) and plot_size_m > 0):
        raise InputError(f"plot_size_m must be positive, got {plot_size_m!r}")
    if plot_length_m is not None and not (isinstance(plot_length_m, int | float) and plot_length_m > 0):
        raise InputError(f"plot_length_m must be positive, got {plot_length_m!r}")
    length_m = plot_size_m if plot_length_m is None else plot_length_m
    plots = f"{plot_size_m} m" if length_m == plot_size_m else f"{length_m} m x {plot_size_m} m"
    geom, src, lonlat = _read_checked(path, layer, crs)
    c = lonlat.centroid
    epsg = utm_epsg(c.x, c.y)  # one zone for the whole field, from its centroid
    utm = _project(geom, _transformer(src, epsg))  # one step from the source CRS: no detour via lon/lat
    source_crs = src.to_string()
    if bearing_deg is None:
        theta = _longest_edge_theta(utm)
    else:
        theta = _grid_theta(_utm_angle_of_bearing(float(bearing_deg), c.x, c.y, epsg))
    eu = np.array([math.cos(theta), math.sin(theta)])
    ev = np.array([math.sin(theta), -math.cos(theta)])
    pts = np.asarray(utm.exterior.coords if hasattr(utm, "exterior") else
                     np.concatenate([np.asarray(g.exterior.coords) for g in utm.geoms]))
    u, v = pts @ eu, pts @ ev
    cols = max(1, math.ceil((u.max() - u.min()) / length_m - 1e-9))
    rows = max(1, math.ceil((v.max() - v.min()) / plot_size_m - 1e-9))
    if rows * cols > MAX_PLOTS:
        raise InputError(f"{path}: a {rows} x {cols} grid of {plots} plots is too large "
                         f"(at most {MAX_PLOTS:,} plots); use larger plots")
    origin = tuple(u.min() * eu + v.min() * ev)
    grid = FieldGrid(rows, cols, plot_size_m, plot_length_m)
    field = GeoField(grid, np.ones(grid.n_plots, bool), epsg, origin, theta, lonlat, utm, str(path), source_crs)
    centres = field.centres_utm()
    mask = shapely.contains_xy(utm, centres[:, 0], centres[:, 1])
    if not mask.any():
        raise InputError(f"{path}: the field is smaller than one {plots} plot")
    _warn_far_apart(path, utm, max(plot_size_m, length_m))
    return GeoField(grid, mask, epsg, origin, theta, lonlat, utm, str(path), source_crs)


#: Parcels farther apart than this many plots (and :data:`FAR_APART_MIN_M`) are warned about.
FAR_APART_PLOTS = 5
FAR_APART_MIN_M = 30.0


def _warn_far_apart(path: str | Path, utm: Any, plot_m: float) -> None:
    """Warn when the boundary's parcels form groups far apart: they are mapped as one field (one
    grid over all of them, the flight crossing the gaps), which may not be what was meant.
    Parcels closer than the threshold to one another form one group (trial plots between
    alleys); the groups are the parts of the union of the parcels grown by half of it."""
    import shapely

    parts = list(getattr(utm, "geoms", ()))
    if len(parts) < 2:
        return
    threshold = max(FAR_APART_PLOTS * plot_m, FAR_APART_MIN_M)
    grown = shapely.union_all(shapely.buffer(np.array(parts, dtype=object), threshold / 2))
    groups = list(getattr(grown, "geoms", [grown]))
    if len(groups) > 1:
        log.warning("%s: its %d parcels lie in %d groups more than %.0f m apart, mapped as one field (the flight "
                    "crosses the gaps); give each group its own file to map it alone", path, len(parts),
                    len(groups), threshold)
