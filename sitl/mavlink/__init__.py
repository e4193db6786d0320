"""MAVLink: the protocol table, mission items and their codec, links and transports, signing.

The one place that knows MAVLink's numbers (read from pymavlink's dialect) and the autopilots'
quirks (:mod:`.protocol`, :mod:`.ardupilot_profile`): the exporter, the ground-station client and
the simulated autopilot all read them from here, never copies, and encode and decode mission
items with the same :mod:`.codec`.

Public names: ``MissionItem``, ``deg_to_int``, the ``CMD_*``, ``FRAME_*``, ``MISSION_*`` and
``RESULT_*`` numbers, ``NAV_COMMANDS``, ``LOCATION_COMMANDS``, ``GLOBAL_FRAMES``, ``result_text``
(:mod:`.protocol`); ``returned_params``, ``stored_item``, ``COPTER_MODES``, ``PLANE_MODES``
(:mod:`.ardupilot_profile`); ``item_from_msg``, ``item_payloads`` (:mod:`.codec`); ``Link``,
``VehicleLink``, ``LinkError``, ``parse_url``, ``connect_vehicle`` (:mod:`.link`); ``PreEncoded``,
``in_process_peer`` (:mod:`.fastpath`); ``TlogWriter`` (:mod:`.tlog`); ``load_signing_key``,
``write_signing_key``, ``configure_signing``, ``make_signing``, ``VerifyingMAVLink`` (:mod:`.signing`).

Uses: core.
"""
