"""The tick scheduler's rules: a missed tick repeats the last command held, and a slow solve is waited for."""

from __future__ import annotations

import asyncio
import threading
import time

import numpy as np

from dhkit.net import protocol as proto
from dhkit.net.ticker import STALE_REASON, SolveThread, stale_repeat


def test_a_stale_repeat_holds_the_last_place_at_zero_velocity():
    last = proto.command_from_message({"seq": 3, "t": 1.0, "dt": 0.02, "mode": "velocity", "chain": "arm",
                                       "q": [0.1, 0.2], "qdot": [0.5, -0.5], "reason": ""})
    stale = stale_repeat(last)
    assert stale.hold and stale.reason == STALE_REASON
    np.testing.assert_array_equal(stale.q, last.q)
    assert not np.any(stale.qdot) and np.any(last.qdot)  # the last one is not changed


def test_a_solve_that_overruns_is_reported_once_per_period_and_its_answer_still_returned():
    release = threading.Event()
    overruns = []
    threads = []

    def quick():
        threads.append(threading.current_thread())
        return "quick"

    def slow():
        release.wait(10.0)
        return "answer"

    def overran():
        overruns.append(1)
        if len(overruns) == 3:
            release.set()

    async def main():
        thread = SolveThread()
        thread.start()
        try:
            thread._threaded = 1  # as after a solve that did not fit its tick: this one in the thread
            return await thread.within(0.01, overran, slow)
        finally:
            thread.shutdown()

    assert asyncio.run(main()) == "answer" and len(overruns) >= 3


def test_a_solve_runs_inline_while_it_fits_and_in_the_thread_for_a_while_after_one_that_did_not():
    """Inline (no hand-off) while a call stays within its share of the period; one that waited sends the next
    INLINE_RETRY calls to the worker thread, where an overrun repeats the command stale; then inline again."""
    from dhkit.net.ticker import INLINE_RETRY

    where = []

    def call(seconds):
        where.append(threading.current_thread() is threading.main_thread())
        time.sleep(seconds)  # waits: no CPU; over INLINE_STALL periods it does not fit either
        return seconds

    def spin(cpu_seconds):
        where.append(threading.current_thread() is threading.main_thread())
        start = time.thread_time()
        while time.thread_time() - start < cpu_seconds:
            pass

    async def main():
        thread = SolveThread()
        thread.start()
        try:
            assert await thread.within(10.0, lambda: None, call, 0.0) == 0.0  # fits: inline
            await thread.within(0.001, lambda: None, call, 0.02)  # inline, and over INLINE_STALL periods of 1 ms
            for _ in range(INLINE_RETRY):
                await thread.within(10.0, lambda: None, call, 0.0)  # in the thread
            await thread.within(10.0, lambda: None, call, 0.0)  # inline again
            await thread.within(0.002, lambda: None, spin, 0.005)  # computes over its share of 2 ms
            await thread.within(10.0, lambda: None, call, 0.0)  # in the thread
        finally:
            thread.shutdown()
        return thread

    thread = asyncio.run(main())
    assert where == [True, True] + [False] * INLINE_RETRY + [True, True, False]
    assert thread.inline_calls == 4 and thread.thread_calls == INLINE_RETRY + 1


def test_the_wake_flag_takes_the_slot_early_and_a_deadline_ends_the_wait():
    from dhkit.net.ticker import WakeFlag

    async def main():
        loop = asyncio.get_running_loop()
        wake = WakeFlag()
        start = loop.time()
        await wake.wait_until(start + 0.01)  # the deadline ends it
        waited = loop.time() - start
        loop.call_soon(wake.set)
        start = loop.time()
        await wake.wait_until(start + 30.0)  # the set ends it, long before the deadline (a hang guard)
        early = loop.time() - start
        assert wake.is_set()
        await wake.wait_until(loop.time() + 30.0)  # already set: returns at once
        wake.clear()
        return waited, early, wake.is_set()

    waited, early, still = asyncio.run(main())
    assert waited >= 0.01 - 1e-3 and early < 30.0 and not still


def test_the_slot_loop_stops_when_cancelled_as_an_input_wakes_it():
    """The server's stop cancels the loop; an input setting the wake event in the same moment must not swallow
    that cancel (Python 3.11's asyncio.wait_for did: the loop ran on and stop waited for it, 60 s in tests)."""
    import asyncio

    from dhkit.net.ticker import WakeFlag, run_slots

    async def main():
        wake, ticks = WakeFlag(), []

        async def tick(dt):
            ticks.append(dt)

        task = asyncio.create_task(run_slots(10.0, wake, tick))  # long slots: it waits on the event
        await asyncio.sleep(0.05)
        assert len(ticks) == 1  # the first slot, then waiting
        wake.set()
        task.cancel()
        done, _ = await asyncio.wait({task}, timeout=5.0)  # a hang guard, not a timing
        return task in done and task.cancelled()

    assert asyncio.run(main())
