"""Test helpers for the solvers: settings under which a solve never reaches a deadline, and a tiny solver."""

from __future__ import annotations

import numpy as np

from dhkit.solvers.base import Solver


def deterministic_settings(ga_generations: int, dls_restarts: int = 3) -> dict[str, dict]:
    """Per registered solver key (``memetic-numpy``: memetic's numpy path), parameters with a time limit no
    solve reaches, so the answers do not depend on the machine's speed; the GA stops by generations."""
    return {
        "ga": {"max_generations": ga_generations, "time_limit": 1000.0},
        "memetic": {"time_limit": 1000.0},
        "memetic-numpy": {"time_limit": 1000.0, "compiled": False},
        "dls": {"restarts": dls_restarts, "time_limit": 1000.0},
        "placo": {"time_limit": 1000.0},
        "placo-best": {"restarts": 3, "time_limit": 1000.0},
    }


class TinySolver(Solver):
    """Best of 16 draws from the solver's RNG: fast, good enough to fill a report or a small grid's files
    where the solver's quality does not matter (register it: ``base._BUILTIN["tiny"] = TINY``)."""

    name = "tiny"

    def _solve(self, request):
        qs = self.rng.uniform(self.robot.lower, self.robot.upper, size=(16, self.robot.n))
        err = np.linalg.norm(self.robot.fk_batch(qs) - request.target, axis=1)
        return qs[int(np.argmin(err))], 16, "sampled"


TINY = f"{__name__}:TinySolver"
