"""sitl: everything that speaks MAVLink.

Sub-packages, bottom to top: :mod:`sitl.mavlink` (protocol table, items, links, signing),
:mod:`sitl.vehicle` (the simulated autopilot), :mod:`sitl.gcs` (the ground-station client) and
:mod:`sitl.launch` (ArduPilot SITL, the lossy relay). The ground side knows the planner only
through the plan and mission data types.
"""
