"""The links to a fleet: one :class:`sitl.mavlink.link.Link` per distinct URL (issue 6 parts 1 and 3).

Connections map vehicle id to URL (``{1: "udpout:127.0.0.1:14561", 2: ...}``) or to a
:class:`~sitl.mavlink.link.VehicleLink` already open. Vehicles sharing one URL share one Link
and are told apart by system id (= vehicle id); a vehicle alone on its URL is whichever
autopilot heartbeats there (ArduPilot SITL instances are all system id 1 unless told
otherwise), or the one of its own system id when that one is heard too.

    with FleetLinks({1: "udpout:127.0.0.1:14561"}, vehicle_wait_s=5) as links:
        v = links.vehicle(1)       # waits for its HEARTBEAT; LinkError naming the URL if none comes
"""

from __future__ import annotations

import threading
from typing import Mapping

from sitl.mavlink.link import VEHICLE_WAIT_S, Link, VehicleLink


def wait_for_vehicle(link: Link, vehicle_id: int, shared: bool, timeout_s: float) -> VehicleLink:
    """Vehicle ``vehicle_id`` on ``link``: by system id when the link is ``shared`` by several vehicles, else the
    first autopilot heard (its own system id if that is heard as well)."""
    if shared:
        return link.wait_vehicle(vehicle_id, timeout_s)
    found = link.wait_vehicle(None, timeout_s)
    return link.vehicle(vehicle_id) if vehicle_id in link.vehicles else found


class FleetLinks:
    """One Link per distinct URL of ``connections``, opened on first use and closed together.

    Parameters: ``connections`` (vehicle id -> URL or open VehicleLink), ``signing_key`` (32 bytes, signs
    every packet of the links opened here), ``vehicle_wait_s`` (for a vehicle's first HEARTBEAT).
    :meth:`vehicle` may be called from one thread per vehicle.
    """

    def __init__(self, connections: Mapping[int, str | VehicleLink], signing_key: bytes | None = None,
                 vehicle_wait_s: float = VEHICLE_WAIT_S):
        self.connections = dict(connections)
        self.signing_key = signing_key
        self.vehicle_wait_s = vehicle_wait_s
        self._links: dict[str, Link] = {}
        self._lock = threading.Lock()

    def shared(self, vehicle_id: int) -> bool:
        """Whether another vehicle is reached through the same URL as ``vehicle_id``."""
        url = self.connections[vehicle_id]
        return sum(1 for c in self.connections.values() if c == url) > 1

    def link(self, url: str) -> Link:
        """The open Link of ``url`` (opened now if it is not yet); LinkError when it cannot open."""
        with self._lock:
            link = self._links.get(url)
            if link is None:
                link = self._links[url] = Link(url, signing_key=self.signing_key).open()
            return link

    def vehicle(self, vehicle_id: int) -> VehicleLink:
        """Wait for vehicle ``vehicle_id`` on its link (:func:`wait_for_vehicle`); LinkError when it is not heard."""
        conn = self.connections[vehicle_id]
        if isinstance(conn, VehicleLink):
            return conn
        return wait_for_vehicle(self.link(conn), vehicle_id, self.shared(vehicle_id), self.vehicle_wait_s)

    def close(self) -> None:
        """Close every link opened here (the VehicleLinks given stay open)."""
        with self._lock:
            for link in self._links.values():
                link.close()
            self._links.clear()

    def __enter__(self) -> "FleetLinks":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
