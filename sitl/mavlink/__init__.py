"""MAVLink: the protocol table, mission items, links and transports, signing.

The one place that knows MAVLink's numbers and the autopilots' quirks (:mod:`.protocol`,
:mod:`.ardupilot_profile`): the exporter, the ground-station client and the simulated
autopilot all read them from here, never copies.

Public names: ``MissionItem``, ``deg_to_int``, the ``CMD_*``, ``FRAME_*`` and ``MISSION_TYPE_*``
numbers, ``NAV_COMMANDS`` (:mod:`.protocol`); ``returned_params`` (:mod:`.ardupilot_profile`);
``Link``, ``VehicleLink``, ``LinkError``, ``parse_url``, ``TlogWriter`` (:mod:`.link`);
``load_signing_key``, ``write_signing_key``, ``configure_signing`` (:mod:`.signing`).

Uses: core.
"""
