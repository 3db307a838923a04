"""The tick scheduler: ``rate`` slots a second (an input may take its slot early) and where the solve runs.

A solve that fits its tick (its CPU time within ``INLINE_SHARE`` of the period) runs inline on the loop's
thread (no hand-off: at 500 Hz the thread's future, wake-up pipe and GIL switches cost as much as the
stages); one that did not, or that waited ``INLINE_STALL`` periods, sends the next ones to a worker
thread, so the event loop keeps reading sockets and the rate is kept while they run: a solve that
overruns there is waited for tick by tick, and each tick missed is the caller's to fill (the stale
repeat). After ``INLINE_RETRY`` calls in the thread the loop tries inline again.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import time
from collections.abc import Awaitable, Callable
from dataclasses import replace

import numpy as np

INLINE_SHARE = 0.75  # a solve is inline while its own CPU time stays within this share of the period ...
INLINE_STALL = 1.0  # ... and its wall time within this many periods: a solve that held the loop past its tick
# (it waited, or the machine preempted it) goes to the thread, where the stale repeat keeps the command rate
INLINE_RETRY = 256  # calls in the thread, after one did not fit, before the next inline try


class WakeFlag:
    """An input's sign that the next tick may take its slot early (``set`` from any callback on the loop).

    A lighter :class:`asyncio.Event` for the slot loop: :meth:`wait_until` waits for it or a deadline
    with one future and one timer, no exception per tick (``asyncio.timeout`` raised and caught one)."""

    def __init__(self):
        self._set = False
        self._waiter: asyncio.Future | None = None

    def is_set(self) -> bool:
        return self._set

    def set(self) -> None:
        self._set = True
        waiter = self._waiter
        if waiter is not None and not waiter.done():
            waiter.set_result(None)

    def clear(self) -> None:
        self._set = False

    async def wait_until(self, deadline: float) -> None:
        """Until set or ``deadline`` [s, the loop's clock, ``time.monotonic``]; cancellable."""
        if self._set:
            return
        loop = asyncio.get_running_loop()
        waiter = self._waiter = loop.create_future()
        timer = loop.call_at(deadline, _release, waiter)
        try:
            await waiter
        finally:
            timer.cancel()
            self._waiter = None


def _release(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_result(None)


async def run_slots(period: float, wake: WakeFlag, tick: Callable[[float], Awaitable[None]]) -> None:
    """Call ``tick(dt)`` on a grid of slots ``period`` [s] apart, forever; ``wake`` set takes a slot early.

    A tick runs at a slot's time, or as soon as ``wake`` is set within one period before it (an input
    then waits for no timer), and every tick uses up one slot: never more than one tick per period on
    average, at most one early tick per slot. ``dt`` is the measured time since the previous tick
    (within 0.1 ms and two periods), so velocities integrate to the real elapsed time.
    """
    loop = asyncio.get_running_loop()
    if loop.time() - time.monotonic() > 1e-3:  # pragma: no cover - every asyncio loop's clock is monotonic
        raise RuntimeError("the event loop's clock is not time.monotonic")
    t0 = time.monotonic()
    slot_index = 0
    last = t0 - period
    while True:
        slot = t0 + slot_index * period
        now = time.monotonic()
        if now < slot:
            if now < slot - period:  # an early tick already took the slot before this one
                await asyncio.sleep(slot - period - now)
            await wake.wait_until(slot)
        now = time.monotonic()
        slot_index = int((now - t0) / period) + 1 if now >= slot else slot_index + 1
        wake.clear()
        dt = min(max(now - last, 1e-4), 2.0 * period)
        last = now
        await tick(dt)


STALE_REASON = "solver overran its time budget"


def stale_repeat(last):
    """The command sent for a tick the solver missed: the last :class:`~dhkit.control.controller.Command`
    again, held, at zero velocity (the rate is kept; the robot does not move on)."""
    return replace(last, qdot=np.zeros_like(last.qdot), hold=True, reason=STALE_REASON)


class SolveThread:
    """Where the controller's calls run (``start()`` before, ``shutdown()`` after): inline on the loop's thread
    while they fit their tick, else in one worker thread (see the module docstring)."""

    def __init__(self):
        self._pool: concurrent.futures.ThreadPoolExecutor | None = None
        self._threaded = 0  # calls left in the thread before the next inline try
        self.inline_calls = 0
        self.thread_calls = 0

    def start(self) -> None:
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="dhkit-solve")

    async def run(self, fn: Callable, *args):
        """``fn(*args)`` in the thread, however long it takes (the warm-up)."""
        return await asyncio.get_running_loop().run_in_executor(self._pool, fn, *args)

    async def within(self, period: float, overran: Callable[[], None], fn: Callable, *args):
        """``fn(*args)``, inline or in the thread; ``overran()`` is called each ``period`` [s] a call in the
        thread has not answered. Its result, or what it raised."""
        if self._threaded <= 0:
            start, cpu = time.perf_counter(), time.thread_time()
            try:
                return fn(*args)
            finally:
                self.inline_calls += 1
                # a solve that computes too long, or held the loop's thread (and so the command stream) past
                # its tick, goes to the thread: there the loop keeps sending while it runs
                if (time.thread_time() - cpu > INLINE_SHARE * period
                        or time.perf_counter() - start > INLINE_STALL * period):
                    self._threaded = INLINE_RETRY
        self._threaded -= 1
        self.thread_calls += 1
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
