"""Flying a mission set: the top floor, the only one that uses planning and MAVLink together.

Public names: ``fly_mission_set``, ``fly_missions``, ``FlyOptions``, ``FlightError``
(:mod:`.fly`: upload, start, monitor, keep time, re-plan, report); ``InFlightReplanner``
(:mod:`.replanner`); ``replan_remaining``, ``load_obstacles`` (:mod:`.remaining`: plan the rest
of a search from where the vehicles are); ``run_demo``, ``DemoOptions`` (:mod:`.demo`).

Uses: core, world, objective, planning, export, sitl.mavlink, sitl.gcs, sitl.launch, sitl.vehicle.
"""
