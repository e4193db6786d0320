"""Ground-station file formats: QGroundControl .plan, QGC WPL 110 .waypoints (mission, fence, rally), GeoJSON."""

from missionplan.export.formats.geojson import mission_set_geojson, write_geojson
from missionplan.export.formats.qgc_plan import plan_document, read_qgc_plan, write_qgc_plan
from missionplan.export.formats.wpl import items_wpl_text, read_wpl, wpl_text, write_items_wpl, write_wpl

__all__ = ["plan_document", "read_qgc_plan", "write_qgc_plan", "read_wpl", "wpl_text", "write_wpl",
           "items_wpl_text", "write_items_wpl", "mission_set_geojson", "write_geojson"]
