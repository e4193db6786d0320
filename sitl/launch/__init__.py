"""Launchers of outside simulators and links: ArduPilot SITL, the lossy UDP relay.

Public names: ``ArduPilotSITL``, ``SITLHome``, ``SITLError`` (:mod:`.ardupilot_sitl`);
``UdpRelay``, ``Impairment`` (:mod:`.relay`).

Uses: core, sitl.mavlink, export (mission types).
"""
