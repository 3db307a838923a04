"""The tick scheduler's rules: a missed tick repeats the last command held, and a slow solve is waited for."""

from __future__ import annotations

import asyncio
import threading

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
            return await thread.within(0.01, overran, slow)
        finally:
            thread.shutdown()

    assert asyncio.run(main()) == "answer" and len(overruns) >= 3


def test_the_slot_loop_stops_when_cancelled_as_an_input_wakes_it():
    """The server's stop cancels the loop; an input setting the wake event in the same moment must not swallow
    that cancel (Python 3.11's asyncio.wait_for did: the loop ran on and stop waited for it, 60 s in tests)."""
    import asyncio

    from dhkit.net.ticker import run_slots

    async def main():
        wake, ticks = asyncio.Event(), []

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
