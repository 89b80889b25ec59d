"""Maps and missions out: GeoTIFF and GeoJSON maps that QGIS opens as they are, QGroundControl
``.plan`` files and ``QGC WPL 110`` waypoint lists that ArduPilot and PX4 accept.

Class numbers, in every file
----------------------------
Files store the class *index*: ``0 .. K-1``, as in fieldscout's arrays, ``truth.npy`` and the
journal; the *label* of index ``k`` is ``"class k+1"``, as in every figure and the paper. The
GeoTIFF class map is uint8 with ``255`` = no data (outside the field), a colour table (the
figures' palette) and category names ``"class 1" .. "class K"``; GeoJSON features carry both
``mpm_class`` (the index) and ``class_label``. Probabilities and confidence are float32 in a
separate ``*_prob.tif`` with ``-1`` = no data.

Missions are built by :func:`fieldscout.autopilot.build_mission` (one builder for files and the
live upload); see there for the items each autopilot gets, and why.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Literal
from xml.sax.saxutils import escape

import numpy as np
from numpy.typing import NDArray

from ..autopilot import (
    Autopilot,
    MissionItem,
    autopilot_from_heartbeat,
    build_mission,
    home_item,
    renumber,
    resolve_autopilot,
)
from ..errors import InputError
from ..mrf.belief_propagation import Posterior
from .field import GeoField

__all__ = [
    "CLASS_NODATA",
    "MAV_CMD_NAV_RETURN_TO_LAUNCH",
    "MAV_CMD_NAV_TAKEOFF",
    "MAV_CMD_NAV_WAYPOINT",
    "PROB_NODATA",
    "HomeAltitudeWarning",
    "class_labels",
    "fence_rings",
    "mission_items",
    "write_geojson",
    "write_geotiff",
    "write_map_rasters",
    "write_qgc_plan",
    "write_wpl",
]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_TAKEOFF = 22
#: Class-map value outside the field (the class indices are 0..K-1).
CLASS_NODATA = 255
#: Probability-raster value outside the field.
PROB_NODATA = -1.0
#: QGroundControl's ``AltMode`` enum (QGroundControlQmlGlobal.h): 1 = AltitudeModeRelative,
#: altitude above home, i.e. MAV_FRAME_GLOBAL_RELATIVE_ALT.
QGC_ALTITUDE_RELATIVE = 1
# The figures' palette (fieldscout.plotting), so that QGIS shows the classes in the same colours.
_CLASS_COLOURS = ["#f7fcb9", "#addd8e", "#41ab5d", "#005a32", "#00331c", "#001a0e"]

FenceMode = Literal["hull", "boundary", "none"]


class HomeAltitudeWarning(UserWarning):
    """A mission file was written without the home altitude (AMSL): 0 m was used."""


def class_labels(n_classes: int) -> list[str]:
    """The labels of class indices ``0 .. K-1``: ``"class 1" .. "class K"``."""
    return [f"class {k + 1}" for k in range(n_classes)]


def _class_rgba(n_classes: int) -> list[tuple[int, ...]]:
    from matplotlib import colormaps
    from matplotlib.colors import to_rgba

    colours = (_CLASS_COLOURS[:n_classes] if n_classes <= len(_CLASS_COLOURS)
               else list(colormaps["viridis"].resampled(n_classes)(range(n_classes))))
    return [tuple(round(255 * c) for c in to_rgba(col)) for col in colours]


def _sibling(path: Path, tag: str) -> Path:
    return path.with_name(f"{path.stem}_{tag}{path.suffix}")


def _write_category_names(tif: Path, names: Sequence[str]) -> Path:
    """GDAL keeps a GeoTIFF band's category names in its PAM sidecar ``<file>.aux.xml``; QGIS
    and gdalinfo read them from there."""
    cats = "".join(f"      <Category>{escape(n)}</Category>\n" for n in names)
    aux = tif.with_name(tif.name + ".aux.xml")
    aux.write_text(f'<PAMDataset>\n  <PAMRasterBand band="1">\n    <CategoryNames>\n{cats}'
                   "    </CategoryNames>\n  </PAMRasterBand>\n</PAMDataset>\n", encoding="utf-8")
    return aux


def _write_class_tif(path: Path, data: NDArray[np.uint8], crs: str, transform, k: int) -> list[Path]:
    import rasterio

    rgba = _class_rgba(k)
    cmap = {v: rgba[v] if v < k else (0, 0, 0, 0) for v in range(256)}
    labels = class_labels(k)
    with rasterio.open(path, "w", driver="GTiff", height=data.shape[0], width=data.shape[1], count=1,
                       dtype="uint8", crs=crs, transform=transform, nodata=CLASS_NODATA, compress="deflate") as dst:
        dst.write(data, 1)
        dst.write_colormap(1, cmap)
        dst.set_band_description(1, "mpm_class")
        dst.update_tags(1, CLASS_VALUES=",".join(map(str, range(k))), CLASS_NAMES=",".join(labels))
        dst.update_tags(CLASS_CONVENTION=f"value k (0..{k - 1}) is 'class k+1'; {CLASS_NODATA} = outside the field",
                        SOFTWARE="fieldscout")
    return [path, _write_category_names(path, labels)]


def _write_prob_tif(path: Path, data: NDArray[np.float32], names: Sequence[str], labels: Sequence[str], crs: str,
                    transform) -> Path:
    import rasterio

    with rasterio.open(path, "w", driver="GTiff", height=data.shape[1], width=data.shape[2], count=data.shape[0],
                       dtype="float32", crs=crs, transform=transform, nodata=PROB_NODATA, compress="deflate") as dst:
        dst.write(data)
        for i, (name, label) in enumerate(zip(names, labels, strict=True), start=1):
            dst.set_band_description(i, name)
            dst.update_tags(i, LABEL=label)
        dst.update_tags(SOFTWARE="fieldscout")
    return path


def _north_up(data: NDArray, field: GeoField, nodata: float, resolution_m: float):
    """``data`` (bands, rows, cols) on the rotated grid resampled (nearest) onto a north-up grid."""
    from rasterio.transform import Affine
    from rasterio.warp import Resampling, reproject

    g = field.grid
    a = field.affine()
    corners = np.array([a @ (c, r) for c, r in ((0, 0), (g.cols, 0), (g.cols, g.rows), (0, g.rows))])
    (minx, miny), (maxx, maxy) = corners.min(axis=0), corners.max(axis=0)
    width = max(1, math.ceil((maxx - minx) / resolution_m - 1e-9))
    height = max(1, math.ceil((maxy - miny) / resolution_m - 1e-9))
    dst_transform = Affine(resolution_m, 0.0, minx, 0.0, -resolution_m, maxy)  # north-up, from the top-left
    out = np.full((data.shape[0], height, width), nodata, dtype=data.dtype)
    crs = f"EPSG:{field.epsg}"
    reproject(data, out, src_transform=a, src_crs=crs, src_nodata=nodata, dst_transform=dst_transform, dst_crs=crs,
              dst_nodata=nodata, resampling=Resampling.nearest)
    return out, dst_transform


def write_map_rasters(posterior: Posterior, field: GeoField, path: str | Path, *, north_up: bool = True,
                      north_up_resolution_m: float | None = None) -> list[Path]:
    """The estimated map as GeoTIFFs: class map, probabilities, and their north-up copies.

    Parameters
    ----------
    posterior : Posterior
        The final beliefs, on ``field.grid``.
    field : GeoField
    path : str or Path
        The class map, e.g. ``map.tif``; the others go beside it.
    north_up : bool
        Also write ``<stem>_northup.tif`` and ``<stem>_prob_northup.tif``: the same maps resampled
        (nearest neighbour) onto an unrotated UTM grid, for web and tiling tools that ignore a
        rotated geotransform.
    north_up_resolution_m : float, optional
        Pixel size of the north-up copies; default half a plot's shorter side, fine enough that
        the pixel under every plot centre keeps that plot's values.

    Returns
    -------
    list of Path
        ``<stem>.tif`` (uint8 class index 0..K-1, 255 outside, colour table, category names "class
        1".."class K"), its ``.aux.xml`` (the category names), ``<stem>_prob.tif`` (float32,
        -1 outside: ``confidence`` = max marginal, ``p_class_0`` .. ``p_class_{K-1}``,
        ``observed`` 1/0), then the north-up copies (class map, its ``.aux.xml``, probabilities).
        All in the field's UTM CRS; the first two are rotated to the grid.
    """
    g = field.grid
    k = posterior.model.n_classes
    if k > CLASS_NODATA:
        raise InputError(f"a uint8 class map holds at most {CLASS_NODATA} classes, got {k}")
    path = Path(path)
    crs = f"EPSG:{field.epsg}"
    inside = field.mask.reshape(g.shape)
    classes = np.where(inside, posterior.map().reshape(g.shape), CLASS_NODATA).astype(np.uint8)
    m = posterior.marginals.reshape(*g.shape, k)
    bands = [m.max(axis=-1), *np.moveaxis(m, -1, 0), posterior.observed_mask.reshape(g.shape)]
    probs = np.stack([np.where(inside, b, PROB_NODATA) for b in bands]).astype(np.float32)
    names = ["confidence", *[f"p_class_{j}" for j in range(k)], "observed"]
    labels = ["max_k P(class)", *[f"P({lab})" for lab in class_labels(k)], "observed (1) or not (0)"]

    written = _write_class_tif(path, classes, crs, field.affine(), k)
    written.append(_write_prob_tif(_sibling(path, "prob"), probs, names, labels, crs, field.affine()))
    if north_up:
        res = float(north_up_resolution_m) if north_up_resolution_m is not None else g.shortest_side_m / 2
        if not (math.isfinite(res) and res > 0):
            raise InputError(f"north_up_resolution_m must be positive, got {north_up_resolution_m!r}")
        nu, tr = _north_up(classes[None], field, CLASS_NODATA, res)
        written += _write_class_tif(_sibling(path, "northup"), nu[0], crs, tr, k)
        nu, tr = _north_up(probs, field, PROB_NODATA, res)
        written.append(_write_prob_tif(_sibling(path, "prob_northup"), nu, names, labels, crs, tr))
    return written


def write_geotiff(posterior: Posterior, field: GeoField, path: str | Path, **options) -> Path:
    """Write the map rasters (see :func:`write_map_rasters`, which takes the same ``options``) and
    return the class map's path; the companions lie beside it (``<stem>_prob.tif``,
    ``<stem>_northup.tif``, ``<stem>_prob_northup.tif``, ``.aux.xml`` sidecars)."""
    return write_map_rasters(posterior, field, path, **options)[0]


def write_geojson(posterior: Posterior, field: GeoField, path: str | Path) -> Path:
    """One WGS84 polygon per plot inside the field, its ring counter-clockwise (RFC 7946 §3.1.6),
    with its class index ``mpm_class`` (0..K-1) and ``class_label`` ("class 1".."class K"),
    confidence, probabilities ``p_class_0`` .. and whether it was observed."""
    g = field.grid
    corners = field.plot_corners_utm()
    lonlat = field.to_lonlat(corners.reshape(-1, 2)).reshape(corners.shape)
    # the grid's axes may be left- or right-handed in UTM; all plots share one winding, which the
    # shoelace sign of the first ring tells
    x, y = lonlat[0, :, 0], lonlat[0, :, 1]
    if float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1])) < 0:
        lonlat = lonlat[:, ::-1]
    mpm = posterior.map()
    conf = posterior.max_marginals()
    obs = posterior.observed_mask
    labels = class_labels(posterior.model.n_classes)
    feats = []
    for i in np.flatnonzero(field.mask):
        r, c = g.rowcol(int(i))
        props = {"plot": int(i), "row": r, "col": c, "mpm_class": int(mpm[i]), "class_label": labels[int(mpm[i])],
                 "confidence": round(float(conf[i]), 5), "observed": bool(obs[i])}
        props.update({f"p_class_{j}": round(float(p), 5) for j, p in enumerate(posterior.marginals[i])})
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "Polygon", "coordinates": [lonlat[i].round(8).tolist()]}})
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": feats}), encoding="utf-8")
    return Path(path)


# -------------------------------------------------------------------------------------- missions
def _home_alt(home_alt_m: float | None) -> float:
    if home_alt_m is None:
        warnings.warn("home_alt_m not given (CLI: --home-alt): the mission's home altitude is written as 0 m "
                      "above mean sea level; ground stations show terrain and AMSL altitudes wrongly",
                      HomeAltitudeWarning, stacklevel=3)
        return 0.0
    alt = float(home_alt_m)
    if not math.isfinite(alt):
        raise InputError(f"home_alt_m must be finite, got {home_alt_m!r}")
    return alt


def _resolve(autopilot: str | Autopilot | None, firmware: int | None = None, vehicle: int | None = None) -> Autopilot:
    if autopilot is not None:
        ap = resolve_autopilot(autopilot)
        if (firmware is not None and firmware != ap.mav_autopilot) or (vehicle is not None and vehicle != ap.mav_type):
            raise InputError(f"firmware={firmware}, vehicle={vehicle} contradict autopilot={ap.value!r}")
        return ap
    if firmware is not None or vehicle is not None:  # the older firmware= / vehicle= keywords
        return autopilot_from_heartbeat(3 if firmware is None else firmware, 2 if vehicle is None else vehicle)
    return Autopilot.ARDUPILOT_COPTER


def mission_items(field: GeoField, launch: int, plots: Sequence[int], altitude_m: float = 20.0, hold_s: float = 4.0,
                  *, autopilot: str | Autopilot = "ardupilot-copter", home_alt_m: float | None = None,
                  **options) -> list[MissionItem]:
    """The route as mission items for ``autopilot``: home at the launch plot's centre (and
    ``home_alt_m`` AMSL), then :func:`fieldscout.autopilot.build_mission` over the plot centres.

    ``options`` go to ``build_mission`` (``camera``, ``return_mode``, ``takeoff_pitch_deg``,
    ``int_frames``). Without ``home_alt_m`` a :class:`HomeAltitudeWarning` is issued and 0 used.
    """
    pts = field.centres_lonlat(np.asarray([launch, *plots], dtype=np.int64))
    home = (float(pts[0, 1]), float(pts[0, 0]), _home_alt(home_alt_m))
    return build_mission(pts[1:, 1], pts[1:, 0], home=home, autopilot=autopilot, altitude_m=altitude_m,
                         hold_s=hold_s, **options)


def fence_rings(field: GeoField, *, launch: int | None = None, mode: FenceMode = "hull",
                margin_m: float = 10.0) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Inclusion geofence polygons for the field, as clockwise, open (lat, lon) rings.

    ``mode="hull"`` (default): the convex hull of the boundary and the launch plot, widened by
    ``margin_m``. A route flies straight legs between plots and home; in a concave field such a
    leg leaves the boundary, and a fence on the boundary itself would trip the autopilot's breach
    action (RTL) mid-survey. The hull contains every such leg. ``mode="boundary"``: the field's
    outer ring as it is (one polygon; fine for convex fields). ``mode="none"``: no fence.
    Feed the rings to :func:`fieldscout.autopilot.fence_items` for a live upload.
    """
    import shapely
    from shapely.geometry import Point
    from shapely.geometry.polygon import orient

    if mode == "none":
        return []
    utm = field.boundary_utm
    if mode == "hull":
        if not (math.isfinite(margin_m) and margin_m >= 0):
            raise InputError(f"fence margin_m must be finite and >= 0, got {margin_m!r}")
        pts = [utm]
        if launch is not None:
            pts.append(Point(*field.centres_utm([int(launch)])[0]))
        hull = shapely.union_all(pts).convex_hull
        # mitred corners keep the hull's few vertices (autopilots store a bounded number of them)
        polys = [hull.buffer(margin_m, join_style="mitre", mitre_limit=2.0) if margin_m > 0 else hull]
    elif mode == "boundary":
        parts = [utm] if utm.geom_type == "Polygon" else list(utm.geoms)
        if len(parts) > 1:
            raise InputError(f"{field.source}: a {len(parts)}-part field cannot be fenced by its boundary "
                             "(the vehicle must cross between the parts); use fence='hull'")
        polys = [shapely.Polygon(parts[0].exterior)]
    else:
        raise InputError(f"unknown fence mode {mode!r}; use 'hull', 'boundary' or 'none'")
    rings = []
    for poly in polys:
        if poly.geom_type != "Polygon":  # a degenerate hull (a line) with no margin
            raise InputError(f"{field.source}: could not make a fence polygon (got a {poly.geom_type})")
        ring = np.asarray(orient(poly, sign=-1.0).exterior.coords)[:-1]  # clockwise in UTM is clockwise on the map
        ll = field.to_lonlat(ring)
        rings.append((ll[:, 1], ll[:, 0]))
    return rings


def _json_number(v: float) -> float | None:
    """QGroundControl writes NaN parameters as JSON null (JSON has no NaN)."""
    return None if math.isnan(v) else float(v)


def _qgc_item(it: MissionItem, jump_id: int) -> dict:
    """A QGC plan ``SimpleItem`` (plan-format doc and ``SimpleMissionItem::save``): altitude keys
    only on items that specify an altitude."""
    item = {"autoContinue": bool(it.autocontinue), "command": it.command, "doJumpId": jump_id, "frame": it.frame,
            "params": [_json_number(v) for v in it.params], "type": "SimpleItem"}
    if it.is_global:
        item.update({"AMSLAltAboveTerrain": None, "Altitude": float(it.z), "AltitudeMode": QGC_ALTITUDE_RELATIVE})
    return dict(sorted(item.items()))


def write_qgc_plan(field: GeoField, launch: int, plots: Sequence[int], path: str | Path, *,
                   altitude_m: float = 20.0, hold_s: float = 4.0, cruise_speed: float = 5.0,
                   hover_speed: float | None = None, autopilot: str | Autopilot | None = None,
                   home_alt_m: float | None = None, camera: str = "auto", return_mode: str = "rtl",
                   fence: FenceMode = "hull", fence_margin_m: float = 10.0, rally_plots: Sequence[int] = (),
                   rally_altitude_m: float | None = None, firmware: int | None = None,
                   vehicle: int | None = None) -> Path:
    """A QGroundControl plan file (``fileType: "Plan"``, QGC's documented plan format).

    Parameters
    ----------
    field, launch, plots
        The field, the launch plot (home) and the plots to photograph, in order.
    path : str or Path
    altitude_m, hold_s, camera, return_mode
        As for :func:`fieldscout.autopilot.build_mission`.
    cruise_speed, hover_speed : float
        ``mission.cruiseSpeed`` (fixed wing) and ``hoverSpeed`` (multirotor, default
        ``cruise_speed``), m/s.
    autopilot : str or Autopilot, optional
        ``"ardupilot-copter"`` (default), ``"ardupilot-plane"`` or ``"px4"``; sets
        ``firmwareType`` / ``vehicleType``. The older ``firmware`` (MAV_AUTOPILOT) and ``vehicle``
        (MAV_TYPE) keywords still pick one.
    home_alt_m : float, optional
        Ground altitude AMSL at the launch plot: ``plannedHomePosition[2]``. Without it a
        :class:`HomeAltitudeWarning` is issued and 0 written.
    fence, fence_margin_m
        ``geoFence`` polygon (see :func:`fence_rings`), clockwise as the format asks.
    rally_plots, rally_altitude_m
        Plots whose centres become rally points, at ``rally_altitude_m`` above home (default
        ``altitude_m``).

    Notes
    -----
    ``mission.items`` leaves home out for every firmware: QGroundControl keeps it as
    ``plannedHomePosition`` and sends it as item 0 to ArduPilot only. Positional items carry
    ``AltitudeMode`` 1 (relative) and ``Altitude``; ``globalPlanAltitudeMode`` is 1 too.
    """
    ap = _resolve(autopilot, firmware, vehicle)
    alt = _home_alt(home_alt_m)
    items = mission_items(field, launch, plots, altitude_m, hold_s, autopilot=ap, home_alt_m=alt, camera=camera,
                          return_mode=return_mode)
    hp = field.centres_lonlat([launch])[0]
    planned_home = [float(hp[1]), float(hp[0]), alt]  # latitude, longitude, AMSL altitude
    simple = [_qgc_item(it, j) for j, it in enumerate((it for it in items if it.role != "home"), start=1)]
    polygons = [{"inclusion": True, "polygon": [[float(a), float(o)] for a, o in zip(la, lo, strict=True)],
                 "version": 1} for la, lo in fence_rings(field, launch=launch, mode=fence, margin_m=fence_margin_m)]
    rally_alt = altitude_m if rally_altitude_m is None else float(rally_altitude_m)
    rally_ll = field.centres_lonlat(np.asarray(rally_plots, dtype=np.int64)) if len(rally_plots) else np.empty((0, 2))
    rally = [[float(lat), float(lon), rally_alt] for lon, lat in rally_ll]
    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "fieldscout",
        "mission": {
            "cruiseSpeed": float(cruise_speed),
            "firmwareType": ap.mav_autopilot,
            "globalPlanAltitudeMode": QGC_ALTITUDE_RELATIVE,
            "hoverSpeed": float(cruise_speed if hover_speed is None else hover_speed),
            "items": simple,
            "plannedHomePosition": planned_home,
            "vehicleType": ap.mav_type,
            "version": 2,
        },
        "rallyPoints": {"points": rally, "version": 2},
        "version": 1,
    }
    Path(path).write_text(json.dumps(plan, indent=2, allow_nan=False), encoding="utf-8")
    return Path(path)


def _wpl_number(v: float, digits: int) -> str:
    return "nan" if math.isnan(v) else f"{v:.{digits}f}"


def write_wpl(field: GeoField, launch: int, plots: Sequence[int], path: str | Path, *,
              altitude_m: float = 20.0, hold_s: float = 4.0, autopilot: str | Autopilot = "ardupilot-copter",
              home_alt_m: float | None = None, camera: str = "auto", return_mode: str = "rtl") -> Path:
    """A ``QGC WPL 110`` waypoint file, as Mission Planner, MAVProxy and pymavlink's ``mavwp``
    read it: one tab-separated line per item (seq, current, frame, command, param1-4, x, y, z,
    autocontinue).

    Line 0 is home (MAV_FRAME_GLOBAL, altitude AMSL) for every autopilot: the format reserves it
    (QGroundControl's loader: "ArduPilot file, planned home position is already in position 0").
    For ArduPilot it is the mission's item 0; for PX4 it is added here and not part of the mission.
    Options as for :func:`write_qgc_plan`.
    """
    ap = resolve_autopilot(autopilot)
    alt = _home_alt(home_alt_m)
    items = mission_items(field, launch, plots, altitude_m, hold_s, autopilot=ap, home_alt_m=alt, camera=camera,
                          return_mode=return_mode)
    if not ap.home_at_seq0:
        hp = field.centres_lonlat([launch])[0]
        items = renumber([home_item(float(hp[1]), float(hp[0]), alt), *items])
    lines = ["QGC WPL 110"]
    for it in items:
        lines.append("\t".join([str(it.seq), str(it.current), str(it.frame), str(it.command),
                                *(_wpl_number(v, 6) for v in (it.param1, it.param2, it.param3, it.param4)),
                                _wpl_number(it.x, 8), _wpl_number(it.y, 8), _wpl_number(it.z, 3),
                                str(it.autocontinue)]))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return Path(path)
