"""The view's drawing geometry (pure numpy): the stick figure from the model's link plan, placements, sizes.

Geometry comes from the D-H table only (one source of truth): the stick figure is the chain's
:class:`~dhkit.model.geometry.LinkPlan`, the same segments the keep-out capsules are; each constant ``C_i``
a segment along the joint axis (its ``d``) then one across it (its ``a``), each prismatic ``J_i`` a thinner
sliding segment. Every size derives from ``robot.workspace.reach``, so a 48 m crane and a 0.65 m youBot
both look right.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dhkit.model.geometry import HOOK_FRACTION, ROPE_FRACTION, SLIDE_FRACTION, default_link_radius


@dataclass(frozen=True)
class Skeleton:
    """A chain's stick figure: ``points (K, 3)`` world [m]; segment ``j`` joins points ``j`` and ``j+1``.

    ``kinds[j]`` is ``"link"`` (a constant part of the chain) or ``"slide"`` (a prismatic joint's
    travel, whose length changes with q). The number of segments does not depend on q.
    """

    points: np.ndarray
    kinds: tuple[str, ...]

    @property
    def n_segments(self) -> int:
        return len(self.kinds)


def skeleton(chain, q, placement: np.ndarray | None = None) -> Skeleton:
    """The stick figure of ``chain`` (a Robot or SubChain) at ``q (n,)``, placed by ``placement (4, 4)``:
    the points of the chain's own link plan (``chain.link_plan``, which the keep-out capsules follow too)."""
    plan = chain.link_plan
    place = None if placement is None else np.asarray(placement, dtype=float)[None]
    return Skeleton(plan.points(chain, np.asarray(q, dtype=float)[None], place)[0], plan.kinds)


def slide_offset(chain, i: int) -> float:
    """For prismatic joint ``i``: the fixed length [m] along its axis drawn before its slide."""
    return float(chain.consts[i + 1][2, 3])


def segment_transform(p0: np.ndarray, p1: np.ndarray, min_length: float) -> np.ndarray:
    """``(4, 4)`` placing a unit-height Meshcat cylinder (axis y, centred) from ``p0`` to ``p1``."""
    axis = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    length = float(np.linalg.norm(axis))
    y = axis / length if length > 1e-12 else np.array([0.0, 0.0, 1.0])
    # Any x, z orthogonal to y do: the cylinder is round.
    helper = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2] = x, y * max(length, min_length), z
    out[:3, 3] = 0.5 * (np.asarray(p0) + np.asarray(p1))
    return out


def z_to_y(frame: np.ndarray) -> np.ndarray:
    """``frame`` turned so that a Meshcat cylinder (axis y) lies along the frame's z axis."""
    turn = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # Rx(+90°): y -> z
    return frame @ turn


@dataclass(frozen=True)
class SceneSizes:
    """Sizes of the drawn parts [m], all proportional to the robot's reach."""

    reach: float
    link_radius: float
    slide_radius: float
    joint_radius: float
    joint_length: float
    tool_radius: float
    target_radius: float
    rope_radius: float
    base_radius: float
    base_height: float
    frame_scale: float

    @classmethod
    def for_reach(cls, reach: float) -> SceneSizes:
        # the model's radius rule (dhkit.model.geometry): the capsules the zones are checked against
        r = default_link_radius(reach)
        return cls(
            reach=reach,
            link_radius=r,
            slide_radius=SLIDE_FRACTION * r,
            joint_radius=1.45 * r,
            joint_length=3.2 * r,
            tool_radius=HOOK_FRACTION * r,
            target_radius=1.3 * r,
            rope_radius=ROPE_FRACTION * r,
            base_radius=4.0 * r,
            base_height=0.8 * r,
            frame_scale=3.5 * r,
        )


def box_edges(lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The 12 edges of an axis-aligned box as 24 points ``(3, 24)`` (Meshcat's LineSegments layout)."""
    corners = np.array(
        [[x, y, z] for x in (lower[0], upper[0]) for y in (lower[1], upper[1]) for z in (lower[2], upper[2])]
    )
    pairs = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([corners[i] for pair in pairs for i in pair], dtype=np.float32).T


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``(3, 3)`` turning direction ``a`` into direction ``b`` (Rodrigues)."""
    a = a / max(np.linalg.norm(a), 1e-12)
    b = b / max(np.linalg.norm(b), 1e-12)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: any half turn about an axis normal to a
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + k + k @ k / (1.0 + c)


__all__ = ["SceneSizes", "Skeleton", "box_edges", "rotation_between", "segment_transform", "skeleton", "slide_offset",
           "z_to_y"]
