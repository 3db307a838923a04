"""What the server tells the operator about the loop itself: a target out of reach, a loop falling behind.

Both are derived from what each tick produced (the command's solver error and success, whether the tick
was stale or late), debounced or rate-limited so that one condition gives one line, not one per tick:

- :class:`ReachWatch`: ``out_of_reach`` once the solver has missed the target (``success`` false, error
  over its tolerance) for ``debounce`` seconds of controller time, with the distance the arm stays from
  it; ``in_reach`` once it has reached it again for as long.
- :class:`LagWatch`: ``falling_behind`` when more than ``threshold`` of the tick slots of a window were
  stale (the solver overran the tick) or late (no tick ran in them at all), at most once per ``every``
  seconds while it lasts, with the fractions; ``on_time`` once a window is clean again.

Each returns a status message (a dict, docs/protocol.md) or ``None``.
"""

from __future__ import annotations

import math

REACH_DEBOUNCE = 0.3  # [s] of controller time a miss (or a hit) must last before the event
LAG_WINDOW = 5.0  # [s] ticks counted together
LAG_THRESHOLD = 0.01  # more than 1 % of a window's tick slots stale or late: falling behind ...
LAG_MIN_BAD = 3  # ... and at least this many (one stale tick is no news)
LAG_EVERY = 10.0  # [s] at most one falling_behind event this often while it lasts


def _length(metres: float) -> str:
    return f"{metres * 1e3:.1f} mm" if metres < 1.0 else f"{metres:.3f} m"


class ReachWatch:
    """``out_of_reach`` / ``in_reach`` from each command (``Command``), debounced over controller time."""

    def __init__(self, tolerance: float, debounce: float = REACH_DEBOUNCE):
        self.tolerance = float(tolerance)
        self.debounce = float(debounce)
        self.out = False
        self._since: float | None = None  # controller time the current contrary condition started
        self.worst = 0.0  # [m] the largest miss while out of reach

    def update(self, cmd) -> dict | None:
        """The status message this command starts, or None. Holds (no target) change nothing."""
        if cmd.hold or cmd.target is None or cmd.error is None:
            return None
        error = float(cmd.error)
        missed = cmd.success is False and error > self.tolerance
        if self.out:
            self.worst = max(self.worst, error)
        if missed == self.out:
            self._since = None
            return None
        if self._since is None:
            self._since = float(cmd.t)
        if float(cmd.t) - self._since < self.debounce - 1e-9:
            return None
        self._since = None
        self.out = missed
        target = [round(float(v), 6) for v in cmd.target]
        if missed:
            self.worst = error
            return {"type": "status", "event": "out_of_reach", "hold": False, "distance": error, "target": target,
                    "message": f"target out of reach: the arm stays {_length(error)} from it (the closest it gets; "
                               f"tolerance {_length(self.tolerance)})"}
        worst, self.worst = self.worst, 0.0
        return {"type": "status", "event": "in_reach", "hold": False, "distance": error, "max_distance": worst,
                "target": target,
                "message": f"target in reach again (within {_length(self.tolerance)}; it was up to "
                           f"{_length(worst)} away)"}


class LagWatch:
    """``falling_behind`` / ``on_time`` from the ticks' timing: ``tick(now)`` once per tick the loop runs,
    ``tick(now, stale=True)`` once per stale repeat. Over each window of wall time, of the ``rate x
    window`` slots the loop should have filled, ``stale`` ones repeated a command (the solver overran the
    tick) and ``late`` ones ran nothing at all (the loop did not get the CPU in time)."""

    def __init__(self, period: float, window: float = LAG_WINDOW, threshold: float = LAG_THRESHOLD,
                 every: float = LAG_EVERY):
        self.period, self.window, self.threshold, self.every = float(period), float(window), float(threshold), every
        self.behind = False
        self._start: float | None = None
        self._ticks = self._stale = 0
        self._told = -math.inf
        self.totals = {"ticks": 0, "stale": 0, "late": 0}

    def pause(self) -> None:
        """Nothing is driving (no input client): the current window is dropped, the next tick starts one."""
        self._start, self._ticks, self._stale = None, 0, 0

    def tick(self, now: float, *, stale: bool = False) -> dict | None:
        """Count one tick (or one stale repeat); at a window's end, the status message it calls for, or None."""
        if self._start is None:
            self._start = now - self.period  # this tick fills the slot that started one period ago
        self._stale += bool(stale)
        self._ticks += not stale
        self.totals["ticks" if not stale else "stale"] += 1
        if now - self._start < self.window:
            return None
        slots = (now - self._start) / self.period
        ticks, stale_n = self._ticks, self._stale
        late_n = int(max(0.0, round(slots - ticks - stale_n)))
        self._start, self._ticks, self._stale = now, 0, 0
        self.totals["late"] += late_n
        slots = max(ticks + stale_n + late_n, 1)
        stale_f, late_f = stale_n / slots, late_n / slots
        if stale_f + late_f > self.threshold and stale_n + late_n >= LAG_MIN_BAD:
            if self.behind and now - self._told < self.every:
                return None
            self.behind, self._told = True, now
            return {"type": "status", "event": "falling_behind", "hold": False, "stale_fraction": stale_f,
                    "late_fraction": late_f, "ticks": ticks, "slots": slots,
                    "message": f"the control loop is falling behind: of the last {slots} ticks {100 * stale_f:.0f} % "
                               f"stale (the solver overran the tick) and {100 * late_f:.0f} % late (not run at all: "
                               "the loop did not get the CPU in time); the machine is too busy for this rate"}
        if self.behind and stale_n + late_n == 0:
            self.behind = False
            return {"type": "status", "event": "on_time", "hold": False, "stale_fraction": 0.0,
                    "late_fraction": 0.0, "ticks": ticks, "slots": slots,
                    "message": f"the control loop keeps its rate again ({ticks} ticks on time)"}
        return None
