"""Who hears what on one :class:`sitl.mavlink.link.Link`: subscribers and the answer-first responders.

Subscribers are kept per message type in tuples that are replaced, never changed in place, so the
receive thread reads them without the lock. Responders answer MISSION_REQUEST(_INT) on the fast path
(:meth:`sitl.mavlink.link.Link.set_responder`); every responder set anywhere in the process is counted
in :class:`sitl.mavlink.fastpath.Polling` (polling pays only while exactly one transfer answers).
"""

from __future__ import annotations

import itertools
import logging
import threading
from typing import Any, Callable, Iterable

from sitl.mavlink.fastpath import Polling

log = logging.getLogger(__name__)


class Subscription:
    """One subscriber: ``callback(msg)`` for messages of ``types`` (None: all) from ``sysid`` (None: any)."""

    __slots__ = ("callback", "types", "sysid", "id")

    def __init__(self, callback, types, sysid, sid):
        self.callback, self.types, self.sysid, self.id = callback, types, sysid, sid


def _types(types: str | Iterable[str] | None) -> frozenset[str] | None:
    if types is None:
        return None
    if isinstance(types, str):
        return frozenset({types})
    return frozenset(types)


class Subscriptions:
    """The subscribers (``by_type``, ``any``) and responders (``responders``: (system id, mission type) ->
    (fn, owner subscription)) of one link; changed under ``lock``, read lock-free by the receive thread."""

    def __init__(self):
        self.lock = threading.Lock()
        self.by_type: dict[str, tuple[Subscription, ...]] = {}
        self.any: tuple[Subscription, ...] = ()
        self.responders: dict[tuple[int, int], tuple[Callable[[int, int], Any], int | None]] = {}
        self._ids = itertools.count(1)

    def add(self, callback: Callable[[Any], None], types: str | Iterable[str] | None,
            system_id: int | None) -> int:
        """Subscribe; returns the handle for :meth:`remove`."""
        sub = Subscription(callback, _types(types), system_id, next(self._ids))
        with self.lock:
            if sub.types is None:
                self.any = self.any + (sub,)
            else:
                for t in sub.types:
                    self.by_type[t] = self.by_type.get(t, ()) + (sub,)
        return sub.id

    def remove(self, handle: int) -> None:
        """Unsubscribe (idempotent)."""
        with self.lock:
            self.any = tuple(s for s in self.any if s.id != handle)
            for t, subs in list(self.by_type.items()):
                self.by_type[t] = tuple(s for s in subs if s.id != handle)

    def set_responder(self, key: tuple[int, int], fn, owner: int | None) -> None:
        """Set (``fn``) or remove (None) the responder for ``key``, counted in :class:`Polling`."""
        with self.lock, Polling.lock:
            if fn is None:
                Polling.responders -= self.responders.pop(key, None) is not None
            else:
                Polling.responders += key not in self.responders
                self.responders[key] = (fn, owner)

    def clear_responders(self) -> None:
        """Remove every responder (a closed link answers nothing)."""
        with self.lock, Polling.lock:
            Polling.responders -= len(self.responders)
            self.responders.clear()

    def deliver(self, msg, mtype: str, src: int, skip: int | None = None) -> None:
        """Call every subscriber of ``mtype`` from ``src`` but ``skip``; a subscriber's exception is logged."""
        for sub in self.by_type.get(mtype, ()) + self.any:
            if (sub.sysid is None or sub.sysid == src) and sub.id != skip:
                try:
                    sub.callback(msg)
                except Exception:  # a subscriber's bug must not stop the link
                    log.exception("subscriber %r failed on %s", sub.callback, mtype)
