"""Launchers of outside simulators and links: ArduPilot SITL, the lossy UDP relay.

Public names: ``ArduPilotSITL`` (:mod:`.ardupilot_sitl`: launch and tear-down); ``InstanceReadiness``,
``ReadinessProbe`` (:mod:`.readiness`); ``SITLHome``, ``mission_params``, ``format_parm``
(:mod:`.parameters`); ``resolve_binary``, ``resolve_defaults``, ``instance_ports``,
``find_free_instances`` (:mod:`.locate`); ``SITLError``, ``SITLInputError`` (:mod:`.errors`);
``UdpRelay``, ``Impairment`` (:mod:`.relay`).

Uses: core, sitl.mavlink, export (mission types).
"""
