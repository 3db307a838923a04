"""Watcher fan-out: each tick's command to the driving view every tick, to the other views decimated.

A watcher (any view but the driving one) gets one tick in ``watch_every``, its phase spreading the
watchers over the ticks; one that falls behind loses ticks, and one that reads nothing for
``WATCHER_STALL`` seconds is dropped. A tick is serialised once, whatever the number of views.
"""

from __future__ import annotations

import socket
from collections.abc import Callable

from dhkit.net.connection import Connection

WATCHER_QUEUE = 4  # commands a watcher may fall behind before its oldest are dropped
WATCHER_STALL = 10.0  # [s] a watcher whose queue stays full this long (it reads nothing) is dropped
WATCHER_WRITE_BUFFER = 16384  # [bytes] a watcher's transport buffer high-water mark


class FanOut:
    """Sends one encoded tick to the views; ``watch_every``: a watcher gets one tick in this many."""

    def __init__(self, watch_every: int):
        self.watch_every = watch_every
        self._phases = 0  # the next watcher's phase (spreads the watchers over the ticks)

    def add(self, view: Connection) -> None:
        """A view said hello: its phase, and small buffers (a pure watcher's kernel buffer too)."""
        view.phase = self._phases % self.watch_every
        self._phases += 1
        view.writer.transport.set_write_buffer_limits(high=WATCHER_WRITE_BUFFER)
        view.high_water = WATCHER_WRITE_BUFFER
        sock = view.writer.get_extra_info("socket")
        if not view.hello.feedback and sock is not None:
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, WATCHER_WRITE_BUFFER * 4)
            except OSError:
                pass

    def send(self, data: bytes, seq: int, driving: Connection | None, views: list, now: float,
             drop: Callable[[Connection], None]) -> None:
        """Tick ``seq``'s line ``data`` to ``driving`` (first), then to the watchers due at ``now`` [s];
        ``drop(view)`` forgets a watcher aborted for reading nothing."""
        if driving is not None:
            driving.send(data)
        every = self.watch_every
        for view in list(views):  # a copy: a watcher may be dropped on the way
            if view is driving or seq % every != view.phase:
                continue
            if view.backlog >= WATCHER_QUEUE:  # behind: it loses this one (decimated further) ...
                view.dropped += 1
                if view.full_since is None:
                    view.full_since = now
                elif now - view.full_since > WATCHER_STALL:  # ... and, reading nothing for long, is dropped
                    view.abort(f"dropped: read nothing for {WATCHER_STALL:g} s")
                    drop(view)
                continue
            view.full_since = None
            view.send(data)
