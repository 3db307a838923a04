"""The tick scheduler: ``rate`` slots a second (an input may take its slot early) and the solver's thread.

A solve runs in one worker thread so the event loop keeps reading sockets; a solve that overruns its
tick is waited for tick by tick, and each tick missed is the caller's to fill (the stale repeat).
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from collections.abc import Awaitable, Callable
from dataclasses import replace

import numpy as np


async def run_slots(period: float, wake: asyncio.Event, tick: Callable[[float], Awaitable[None]]) -> None:
    """Call ``tick(dt)`` on a grid of slots ``period`` [s] apart, forever; ``wake`` set takes a slot early.

    A tick runs at a slot's time, or as soon as ``wake`` is set within one period before it (an input
    then waits for no timer), and every tick uses up one slot: never more than one tick per period on
    average, at most one early tick per slot. ``dt`` is the measured time since the previous tick
    (within 0.1 ms and two periods), so velocities integrate to the real elapsed time.
    """
    t0 = time.monotonic()
    slot_index = 0
    last = t0 - period
    while True:
        slot = t0 + slot_index * period
        now = time.monotonic()
        if now < slot:
            if now < slot - period:  # an early tick already took the slot before this one
                await asyncio.sleep(slot - period - now)
            if not wake.is_set():
                try:  # asyncio.timeout, not wait_for: Python 3.11's wait_for may swallow the loop's cancel when
                    # the event is set at the same moment, and the server's stop then waits for ever
                    async with asyncio.timeout(max(0.0, slot - time.monotonic())):
                        await wake.wait()
                except TimeoutError:
                    pass
        now = time.monotonic()
        slot_index = int((now - t0) / period) + 1 if now >= slot else slot_index + 1
        wake.clear()
        dt = float(np.clip(now - last, 1e-4, 2.0 * period))
        last = now
        await tick(dt)


STALE_REASON = "solver overran its time budget"


def stale_repeat(last):
    """The command sent for a tick the solver missed: the last :class:`~dhkit.control.controller.Command`
    again, held, at zero velocity (the rate is kept; the robot does not move on)."""
    return replace(last, qdot=np.zeros_like(last.qdot), hold=True, reason=STALE_REASON)


class SolveThread:
    """The one worker thread the controller's calls run in (``start()`` before, ``shutdown()`` after)."""

    def __init__(self):
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None

    def start(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="dhkit-solve")

    async def run(self, fn: Callable, *args):
        """``fn(*args)`` in the thread, however long it takes (the warm-up)."""
        return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)

    async def within(self, period: float, overran: Callable[[], None], fn: Callable, *args):
        """``fn(*args)`` in the thread; ``overran()`` is called each ``period`` [s] it has not answered.
        Its result, or what it raised."""
        future = asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)
        done, _ = await asyncio.wait({future}, timeout=period)
        while not done:  # a solver overran its budget: the caller keeps the rate
            overran()
            done, _ = await asyncio.wait({future}, timeout=period)
        return future.result()

    def shutdown(self) -> None:
        """A solve still running ends by its own time budget; nobody waits for it here."""
        if self._pool:
            self._pool.shutdown(wait=False, cancel_futures=True)
