"""The ground-station client: everything a GCS does with a vehicle over a link.

Public names: ``FleetLinks`` (:mod:`.connections`); ``MissionClient``, ``TransferError``,
``TransferReport`` (:mod:`.transfer`); ``UploadEngine``, ``DownloadEngine``, ``Turnaround``
(:mod:`.transfer_engine`); ``compare_items`` (:mod:`.verify`); ``FleetUploader``
(:mod:`.fleet_upload`); ``FLIGHT_STREAMS_HZ``, ``request_streams`` (:mod:`.streams`);
``CommandClient``, ``CommandFailed`` (:mod:`.command_client`); ``start_fleet``
(:mod:`.fleet_start`); ``FlightMonitor``, ``LiveView``, ``tracks_from_tlog`` (:mod:`.monitor`);
``make_keeper``, ``MODES`` (:mod:`.timekeeping`); ``SearchSchedule``, ``plan_clock``
(:mod:`.schedule`); ``FlightReport``, ``Track``, ``build_report`` (:mod:`.report`, its measures in
:mod:`.report_measures`); ``write_report_figures`` (:mod:`.report_figures`).

Uses: core, sitl.mavlink, world (geodesy, the grid of the flown payoff), objective (flown payoff), export
(mission types).
"""
