"""The sockets under a :class:`sitl.mavlink.link.Link`: UDP (``udpin``, ``udpout``) and TCP (``tcp``, ``tcpin``).

A transport is made from a parsed endpoint (``kind``, ``host``, ``port``: :func:`sitl.mavlink.link.parse_url`)
and offers ``recv()`` -> (data, address), ``send(data, address)`` (None: the default peer),
``local_address`` and ``close()``. UDP sockets block without a timeout (one syscall per datagram);
``UdpTransport.wake`` unblocks the receive thread on close.
"""

from __future__ import annotations

import logging
import socket
import threading
from dataclasses import dataclass

log = logging.getLogger(__name__)

RECV_POLL_S = 0.2  # a TCP receive wakes this often to notice close()
TCP_CONNECT_TIMEOUT_S = 5.0
UDP_BUFFER_BYTES = 1 << 20
MAX_DATAGRAM = 65535


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection URL: kind in {udpin, udpout, tcp, tcpin}, host, port."""

    kind: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


class UdpTransport:
    """One UDP socket: bound to the endpoint (udpin), or to an ephemeral port sending to it (udpout)."""

    def __init__(self, ep: Endpoint):
        self.ep = ep
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, UDP_BUFFER_BYTES)
            except OSError:
                pass
        if ep.kind == "udpin":
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.bind((ep.host, ep.port))
            self.default_addr = None
        else:
            self.sock.bind(("0.0.0.0" if ep.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0))
            self.default_addr = (socket.gethostbyname(ep.host), ep.port)
        # blocking, no timeout: one syscall per datagram (a timeout adds a poll each time); close() wakes it
        self.sock.settimeout(None)

    def wake(self) -> None:
        """Unblock the receive thread (an empty datagram to ourselves)."""
        host, port = self.sock.getsockname()
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                s.sendto(b"", ("127.0.0.1" if host == "0.0.0.0" else host, port))
        except OSError:
            pass

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def recv(self):
        data, addr = self.sock.recvfrom(MAX_DATAGRAM)
        return data, addr

    def send(self, data: bytes, addr) -> None:
        addr = addr or self.default_addr
        if addr is None:
            return  # udpin before anybody spoke: nowhere to send yet
        try:
            self.sock.sendto(data, addr)
        except OSError as exc:  # e.g. ECONNREFUSED from an earlier ICMP: UDP is lossy anyway
            log.debug("sendto %s: %s", addr, exc)

    def close(self) -> None:
        self.sock.close()


class TcpTransport:
    """One TCP connection: to the endpoint (tcp), or the first client accepted on it (tcpin)."""

    def __init__(self, ep: Endpoint):
        self.ep = ep
        self.default_addr = (ep.host, ep.port)
        self._server = None
        if ep.kind == "tcpin":
            self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._server.bind((ep.host, ep.port))
            self._server.listen(1)
            self._server.settimeout(RECV_POLL_S)
            self.sock = None
        else:
            self.sock = socket.create_connection((ep.host, ep.port), timeout=TCP_CONNECT_TIMEOUT_S)
            self._setup(self.sock)
        self._wlock = threading.Lock()

    @staticmethod
    def _setup(sock):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(RECV_POLL_S)

    @property
    def local_address(self):
        return (self._server or self.sock).getsockname()

    def recv(self):
        if self.sock is None:
            conn, _ = self._server.accept()
            self._setup(conn)
            self.sock = conn
        data = self.sock.recv(MAX_DATAGRAM)
        if not data:
            raise ConnectionResetError("peer closed the TCP connection")
        return data, self.default_addr

    def send(self, data: bytes, addr) -> None:
        if self.sock is None:
            return
        with self._wlock:
            try:
                self.sock.sendall(data)
            except OSError as exc:
                log.debug("tcp send: %s", exc)

    def close(self) -> None:
        for s in (self.sock, self._server):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass



def open_transport(ep: Endpoint) -> UdpTransport | TcpTransport:
    """The transport for a parsed endpoint (raises OSError when the socket cannot be opened)."""
    return UdpTransport(ep) if ep.kind.startswith("udp") else TcpTransport(ep)
