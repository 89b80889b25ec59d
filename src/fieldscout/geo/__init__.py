"""Real fields: boundaries in (GeoJSON, KML, shapefile -> grid in UTM), maps out (GeoTIFF,
GeoJSON), mission files out (QGroundControl ``.plan``, ``QGC WPL 110``)."""

from .export import write_geojson, write_geotiff, write_qgc_plan, write_wpl
from .field import GeoField, load_field, read_boundary, utm_epsg

__all__ = ["GeoField", "load_field", "read_boundary", "utm_epsg", "write_geojson", "write_geotiff",
           "write_qgc_plan", "write_wpl"]
