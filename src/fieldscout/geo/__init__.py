"""Real fields: boundaries in (GeoJSON, KML, shapefile, GeoPackage, FlatGeobuf in any CRS -> grid
in UTM), maps out (GeoTIFF, GeoJSON), mission files out (QGroundControl ``.plan``, ``QGC WPL 110``)."""

from .export import (
    CLASS_NODATA,
    PROB_NODATA,
    HomeAltitudeWarning,
    class_labels,
    fence_rings,
    mission_items,
    write_geojson,
    write_geotiff,
    write_map_rasters,
    write_qgc_plan,
    write_wpl,
)
from .field import BOUNDARY_FORMATS, GeoField, geodesic_m, load_field, read_boundary, utm_epsg

__all__ = [
    "BOUNDARY_FORMATS",
    "CLASS_NODATA",
    "PROB_NODATA",
    "GeoField",
    "HomeAltitudeWarning",
    "class_labels",
    "fence_rings",
    "geodesic_m",
    "load_field",
    "mission_items",
    "read_boundary",
    "utm_epsg",
    "write_geojson",
    "write_geotiff",
    "write_map_rasters",
    "write_qgc_plan",
    "write_wpl",
]
