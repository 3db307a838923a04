"""A study's cells, each one deterministic task with its key, and the target sets they solve.

A cell is one robot, one solver setting, one batch of targets, one mode, one seed and one repetition.
Its ``key`` hashes all of these (the robot by :func:`dhkit.model.fingerprint.robot_key`, which covers
its zones, limits and sub-chain too; the targets by their coordinates); ``setting_key`` is the key
without the batch, the seed of the cell's random numbers (with the target's index).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dhkit.sweeps.study import SolverSetting, Study
from dhkit.tables import read_targets

CELL_VERSION = 1  # bump when the meaning of a cell's result changes: old results are then recomputed


@dataclass(frozen=True)
class TargetSet:
    """Named targets ``points`` ``(N, 3)`` [m] of one robot; ``warm_order`` the order a warm run visits."""

    name: str  # "grid8", "random100", "csv:targets.csv"
    points: np.ndarray = field(repr=False, compare=False)
    warm_order: np.ndarray = field(repr=False, compare=False)


@dataclass(frozen=True)
class Cell:
    """One task: ``robot`` x ``setting`` x targets ``indices`` of ``target_set`` x ``mode`` x ``seed`` x repetition.

    ``points`` ``(len(indices), 3)`` [m] are the targets in the order they are solved (snake order in a
    warm cell). ``robot_source`` is what :func:`dhkit.load_robot` takes (shipped name or file path).
    """

    key: str
    setting_key: str
    robot: str
    robot_source: str
    fingerprint: str  # robot_key of the robot (64 hex digits; the first 16 are its fingerprint)
    setting: SolverSetting
    target_set: str
    batch: int
    indices: tuple[int, ...]
    mode: str
    seed: int
    repetition: int
    points: np.ndarray = field(repr=False, compare=False)


def study_cells(study: Study) -> list[Cell]:
    """Every cell of ``study``, in a fixed order (robot, target set, setting, mode, seed, repetition, batch)."""
    from dhkit import load_robot
    from dhkit.model.fingerprint import robot_key

    out: list[Cell] = []
    for robot_name in study.robots:
        robot = load_robot(robot_name)
        fingerprint = robot_key(robot.spec)
        for tset in target_sets(robot, study.targets, study.path):
            points_hash = hashlib.sha256(np.ascontiguousarray(tset.points, dtype=np.float64).tobytes()).hexdigest()
            for setting, mode, seed, rep in itertools.product(
                study.solvers, study.modes, study.seeds, range(study.repetitions)
            ):
                ident = {
                    "v": CELL_VERSION,
                    "robot": fingerprint,
                    "solver": setting.name,
                    "params": [[k, v] for k, v in setting.params],
                    "targets": points_hash,
                    "mode": mode,
                    "seed": seed,
                    "repetition": rep,
                }
                setting_key = _hash(ident)
                order = tset.warm_order if mode == "warm" else np.arange(len(tset.points))
                for b, start in enumerate(range(0, len(order), study.batch)):
                    idx = tuple(int(i) for i in order[start : start + study.batch])
                    key = _hash({**ident, "indices": idx})
                    out.append(
                        Cell(
                            key=key,
                            setting_key=setting_key,
                            robot=robot.name,
                            robot_source=robot_name,
                            fingerprint=fingerprint,
                            setting=setting,
                            target_set=tset.name,
                            batch=b,
                            indices=idx,
                            mode=mode,
                            seed=seed,
                            repetition=rep,
                            points=tset.points[list(idx)],
                        )
                    )
    return out


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=repr).encode()).hexdigest()[:20]


def target_sets(robot, targets: dict[str, Any], study_path: Path | None = None) -> list[TargetSet]:
    """The study's target sets for one robot (grid, random, CSV), each with its warm order."""
    from dhkit.model.workspace import snake_order

    out = []
    if "grid" in targets:
        n = targets["grid"]
        out.append(TargetSet(f"grid{n}", robot.workspace.grid(n), snake_order(n)))
    if "random" in targets:
        count = targets["random"]
        rng = np.random.default_rng(np.random.SeedSequence([targets.get("seed", 0), count]))
        q = rng.uniform(robot.lower, robot.upper, size=(count, robot.n))
        points = robot.fk_batch(q)
        out.append(TargetSet(f"random{count}", points, np.arange(count)))
    if "csv" in targets:
        points = read_targets(Path(targets["csv"]), pose=False).data
        out.append(TargetSet(f"csv:{Path(targets['csv']).name}", points, np.arange(len(points))))
    return out
