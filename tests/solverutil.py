"""Test helpers for the solvers: settings under which a solve never reaches a deadline."""

from __future__ import annotations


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
