"""Export: a plan becomes a mission set, the MAVLink missions, fences and rally points per vehicle.

Owns mission building (:mod:`.build`: ``MissionBuilder``, ``MissionOptions``, ``build_missions``),
the timeline (:mod:`.timing`), geofences (:mod:`.fence`), the mission set on disk with its
manifest (:mod:`.missionset`: ``export_mission_set``, ``load_mission_set``), a vehicle's mission
as data (:mod:`.mission`: ``VehicleMission``) and the ground-station file formats
(:mod:`.formats`: QGroundControl ``.plan``, Mission Planner ``.waypoints``, GeoJSON).

Uses: core, world (geometry, geodesy), sitl.mavlink (the protocol table and ``MissionItem``).
"""
