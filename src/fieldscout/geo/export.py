"""Maps and missions out: GeoTIFF and GeoJSON maps that QGIS opens as they are, QGroundControl
``.plan`` files and MAVLink ``QGC WPL 110`` waypoint lists."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..mrf.belief_propagation import Posterior
from .field import GeoField

__all__ = ["MAV_CMD_NAV_RETURN_TO_LAUNCH", "MAV_CMD_NAV_WAYPOINT", "mission_items", "write_geojson", "write_geotiff",
           "write_qgc_plan", "write_wpl"]

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
NODATA = -1.0


def write_geotiff(posterior: Posterior, field: GeoField, path: str | Path) -> Path:
    """Bands: 1 MPM class (0..K-1), 2 max-marginal confidence, 3..K+2 P(class k), K+3 observed
    (1/0); float32, nodata -1 outside the field; UTM CRS, rotated to the field's axes."""
    import rasterio

    g = field.grid
    k = posterior.model.n_classes
    inside = field.mask.reshape(g.shape)
    m = posterior.marginals.reshape(*g.shape, k)
    bands = [posterior.map().reshape(g.shape), m.max(axis=-1), *np.moveaxis(m, -1, 0),
             posterior.observed_mask.reshape(g.shape)]
    names = ["mpm_class", "confidence", *[f"p_class_{j}" for j in range(k)], "observed"]
    data = np.stack([np.where(inside, b, NODATA) for b in bands]).astype(np.float32)
    path = Path(path)
    with rasterio.open(path, "w", driver="GTiff", height=g.rows, width=g.cols, count=len(bands),
                       dtype="float32", crs=f"EPSG:{field.epsg}", transform=field.affine(), nodata=NODATA) as dst:
        dst.write(data)
        for i, name in enumerate(names, start=1):
            dst.set_band_description(i, name)
    return path


def write_geojson(posterior: Posterior, field: GeoField, path: str | Path) -> Path:
    """One WGS84 polygon per plot inside the field, with its class, confidence, probabilities
    and whether it was observed."""
    g = field.grid
    corners = field.plot_corners_utm()
    lonlat = field.to_lonlat(corners.reshape(-1, 2)).reshape(corners.shape)
    mpm = posterior.map()
    conf = posterior.max_marginals()
    obs = posterior.observed_mask
    feats = []
    for i in np.flatnonzero(field.mask):
        r, c = g.rowcol(int(i))
        props = {"plot": int(i), "row": r, "col": c, "mpm_class": int(mpm[i]), "confidence": round(float(conf[i]), 5),
                 "observed": bool(obs[i])}
        props.update({f"p_class_{j}": round(float(p), 5) for j, p in enumerate(posterior.marginals[i])})
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "Polygon", "coordinates": [lonlat[i].round(8).tolist()]}})
    Path(path).write_text(json.dumps({"type": "FeatureCollection", "features": feats}), encoding="utf-8")
    return Path(path)


def mission_items(field: GeoField, launch: int, plots: Sequence[int], altitude_m: float,
                  hold_s: float) -> list[dict]:
    """The route as MAVLink items: 0 home (ArduPilot), a waypoint with hold per observation,
    return to launch."""
    pts = field.centres_lonlat(np.asarray([launch, *plots], dtype=np.int64))
    items = [{"command": MAV_CMD_NAV_WAYPOINT, "lon": pts[0, 0], "lat": pts[0, 1], "alt": 0.0, "hold": 0.0,
              "frame": 0}]
    for lon, lat in pts[1:]:
        items.append({"command": MAV_CMD_NAV_WAYPOINT, "lon": lon, "lat": lat, "alt": altitude_m, "hold": hold_s,
                      "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT})
    items.append({"command": MAV_CMD_NAV_RETURN_TO_LAUNCH, "lon": 0.0, "lat": 0.0, "alt": 0.0, "hold": 0.0,
                  "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT})
    return items


def write_qgc_plan(field: GeoField, launch: int, plots: Sequence[int], path: str | Path, *,
                   altitude_m: float = 20.0, hold_s: float = 4.0, cruise_speed: float = 5.0,
                   firmware: int = 3, vehicle: int = 2) -> Path:
    """A QGroundControl plan (JSON ``fileType: "Plan"``): the route, the field as geofence.

    ``firmware`` 3 = ArduPilot, ``vehicle`` 2 = quadrotor (MAV_AUTOPILOT / MAV_TYPE).
    """
    items = mission_items(field, launch, plots, altitude_m, hold_s)
    home = items[0]
    qgc_items = []
    for seq, it in enumerate(items[1:], start=1):
        qgc_items.append({
            "type": "SimpleItem", "autoContinue": True, "command": it["command"], "doJumpId": seq,
            "frame": it["frame"], "params": [it["hold"], 0, 0, None, it["lat"], it["lon"], it["alt"]],
        })
    boundary = field.boundary_lonlat
    rings = [boundary] if hasattr(boundary, "exterior") else list(boundary.geoms)
    fence = [{"inclusion": True, "version": 1,
              "polygon": [[lat, lon] for lon, lat in list(poly.exterior.coords)[:-1]]} for poly in rings]
    plan = {
        "fileType": "Plan",
        "version": 1,
        "groundStation": "fieldscout",
        "mission": {
            "version": 2,
            "firmwareType": firmware,
            "vehicleType": vehicle,
            "cruiseSpeed": cruise_speed,
            "hoverSpeed": cruise_speed,
            "plannedHomePosition": [home["lat"], home["lon"], 0],
            "items": qgc_items,
        },
        "geoFence": {"version": 2, "polygons": fence, "circles": []},
        "rallyPoints": {"version": 2, "points": []},
    }
    Path(path).write_text(json.dumps(plan, indent=2), encoding="utf-8")
    return Path(path)


def write_wpl(field: GeoField, launch: int, plots: Sequence[int], path: str | Path, *,
              altitude_m: float = 20.0, hold_s: float = 4.0) -> Path:
    """A ``QGC WPL 110`` waypoint file (item 0 is home, as ArduPilot expects)."""
    items = mission_items(field, launch, plots, altitude_m, hold_s)
    lines = ["QGC WPL 110"]
    for seq, it in enumerate(items):
        current = 1 if seq == 0 else 0
        lines.append("\t".join(str(x) for x in (
            seq, current, it["frame"], it["command"], f"{it['hold']:.6g}", 0, 0, 0,
            f"{it['lat']:.8f}", f"{it['lon']:.8f}", f"{it['alt']:.3f}", 1)))
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return Path(path)
