"""Seeded generator of random planning scenarios (make bench-plan): obstacles, targets, widths, limits."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np

from host.dynamics import Rect, gripper_pose
from host.errors import UsageError
from host.plan import collision, scenario
from host.plan.scenario import Scenario


def _target(rng: random.Random, base: Scenario) -> tuple[tuple[float, float], float]:
    """A gripper pose of a random arm configuration with the chaser at its start, the elbow bent
    (links 1-2 at most 0.8 of their reach, so the chaser's recoil cannot take it out of reach)."""
    joints = [rng.uniform(-0.6, 1.4), rng.uniform(-2.2, -0.7), rng.uniform(-1.6, 0.6)]
    pose = gripper_pose(base.params(), [*base.q0[:3], *joints])
    return (float(pose[0]), float(pose[1])), float(pose[2])


def _obstacle(rng: random.Random, start: np.ndarray, target: tuple[float, float]) -> Rect:
    """A rectangle near the segment start gripper -> target (where it is in the way)."""
    u = rng.uniform(0.3, 0.8)
    c = start + u * (np.asarray(target) - start) + np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1)])
    return Rect(
        (float(c[0]), float(c[1])),
        rng.uniform(0.04, 0.16),
        rng.uniform(0.08, 0.3),
        rng.choice([0.0, rng.uniform(-math.pi / 2, math.pi / 2)]),
    )


def _variant(rng: random.Random, base: Scenario) -> Scenario:
    target, psi = _target(rng, base)
    start = gripper_pose(base.params(), base.q0)[:2]
    obstacles = tuple(_obstacle(rng, start, target) for _ in range(rng.choice([1, 1, 2, 3])))
    width = rng.choice([0.0, 0.0, 0.02, 0.04, 0.06])
    margin = rng.choice([0.0, 0.0, 0.01, 0.02, 0.03])
    ranges: tuple[tuple[float, float], ...] = scenario.NO_RANGES
    if rng.random() < 0.3:
        ranges = tuple(
            (q - math.radians(rng.uniform(100, 170)), q + math.radians(rng.uniform(100, 170)))
            for q in base.q0[3:]
        )
    size = (0.5, 0.5) if rng.random() < 0.3 else (0.0, 0.0)
    return replace(
        base,
        source=f"generated[{rng.random():.6f}]",
        target_position=target,
        target_orientation=psi,
        obstacles=obstacles,
        widths=(width, width, width),
        margin=margin,
        joint_ranges=ranges,
        chaser_size=size,
    )


def _arm_at_target(s: Scenario, elbow: float) -> tuple[float, ...] | None:
    """q with the chaser at its start and the gripper at the target (planar inverse kinematics)."""
    x, y, psi = s.q0[0], s.q0[1], s.q0[2]
    c, si = math.cos(psi), math.sin(psi)
    mx, my = x + c * s.mount[0] - si * s.mount[1], y + si * s.mount[0] + c * s.mount[1]
    l1, l2, l3 = (link.length for link in s.links)
    wx = s.target_position[0] - l3 * math.cos(s.target_orientation) - mx
    wy = s.target_position[1] - l3 * math.sin(s.target_orientation) - my
    c2 = (wx * wx + wy * wy - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if abs(c2) > 1.0:
        return None
    t2 = elbow * math.acos(c2)
    t1 = math.atan2(wy, wx) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2)) - psi
    return (x, y, psi, t1, t2, s.target_orientation - psi - t1 - t2)


def _valid(s: Scenario) -> bool:
    """A start that is free, a target outside every safe zone, and a free arm configuration at the
    target (with the chaser where it starts): solvable in principle, not necessarily by every planner."""
    try:
        scenario.check_geometry(s)
    except UsageError:
        return False
    zone = 0.5 * s.widths[2] + s.margin
    if not all(collision.point_distance(s.target_position, o) > zone for o in s.obstacles):
        return False
    model = s.model()
    for elbow in (1.0, -1.0):
        q = _arm_at_target(s, elbow)
        if q is not None and collision.path_clearances(s.params(), model, q).collision(model) is None:
            return True
    return False


def scenarios(base: Scenario, n: int, seed: int = 2026) -> list[Scenario]:
    """n valid random variants of the base scenario (same system and OVF coefficients), fixed by the seed."""
    rng = random.Random(seed)
    out: list[Scenario] = []
    while len(out) < n:
        s = _variant(rng, base)
        if _valid(s):
            out.append(replace(s, source=f"generated[{len(out)}]"))
    return out
