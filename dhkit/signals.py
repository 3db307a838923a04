"""Signal handling: SIGINT/SIGTERM stop an event loop cleanly; SIGTERM runs a block's ``finally`` clauses."""

from __future__ import annotations

import asyncio
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager


def run_until_signalled(coro, grace: float = 0.8) -> tuple[object, int | None]:
    """Run ``coro`` in a new event loop until it returns or SIGINT/SIGTERM arrives.

    Returns ``(result, None)``, or ``(None, signal number)`` once a signal cancelled it. The first
    signal cancels the coroutine, whose ``finally`` clauses then shut everything down; a second one
    while that runs is ignored (``timeout -s INT`` sends two: to the process and to its group), so
    shutdown never breaks off with a ``KeyboardInterrupt`` half-way; a third exits at once. Whatever
    the shutdown waits for (a solve, a peer that does not read), the process ends ``grace`` seconds
    after the first signal (status 128 + the signal's number), so Ctrl-C and SIGTERM always stop it
    within a second. Outside the main thread, signals cannot be caught: it is a plain :func:`asyncio.run`.
    """
    received: list[int] = []

    def force_exit(signum: int) -> None:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except Exception:  # a closed pipe must not keep the process alive
            pass
        os.write(2, b"stopped (the shutdown took too long)\n")
        os._exit(128 + signum)

    async def main():
        loop = asyncio.get_running_loop()
        task = asyncio.current_task()

        def on_signal(signum: int) -> None:
            received.append(signum)
            if len(received) == 1:
                task.cancel()
                timer = threading.Timer(grace, force_exit, (signum,))
                timer.daemon = True
                timer.start()
            elif len(received) >= 3:  # the user insists: do not wait for the shutdown
                os._exit(128 + received[0])

        installed = []
        for signum in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(signum, on_signal, signum)
                installed.append(signum)
            except (NotImplementedError, RuntimeError, ValueError):  # not the main thread
                pass
        try:
            return await coro
        except asyncio.CancelledError:
            if received:
                return None
            raise
        finally:
            # Keep ignoring signals while the loop shuts down (the handlers stay until the loop closes).
            for signum in installed:
                loop.add_signal_handler(signum, received.append, signum)

    result = asyncio.run(main())
    return result, (received[0] if received else None)


@contextmanager
def sigterm_as_exit() -> Iterator[None]:
    """Within the block, SIGTERM raises SystemExit so that ``finally`` clauses (server cleanup) run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


__all__ = ["run_until_signalled", "sigterm_as_exit"]
