"""Seeded generator of random planning scenarios (make bench-plan): a documented feasible/infeasible mix."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import numpy as np

from host._shared import lib
from host.dynamics import Rect, gripper_pose, system_com
from host.errors import UsageError
from host.plan import fallback, scenario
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


# The mix of the generated set: the share of targets made infeasible on purpose (so the bench sees
# refusals too), half out of reach of the arm from any chaser pose, half with link 3 (fixed by the
# target pose) through an obstacle. Every other scenario has a free arm configuration at the target.
INFEASIBLE_SHARE = 0.1


def _out_of_reach(rng: random.Random, s: Scenario) -> Scenario:
    """The target pushed radially beyond the arm's reach about the system CoM (which zero momentum fixes)."""
    centre = system_com(s.params(), s.q0)
    d = np.asarray(s.target_position) - centre
    far = centre + d / max(float(np.hypot(*d)), 1e-9) * rng.uniform(2.0, 2.5)
    return replace(s, target_position=(float(far[0]), float(far[1])))


def _link3_blocked(rng: random.Random, s: Scenario) -> Scenario:
    """An obstacle across the middle of link 3 at the target pose (the gripper itself stays outside it)."""
    l3 = s.links[2].length
    u = rng.uniform(0.35, 0.65)
    c = (
        s.target_position[0] - u * l3 * math.cos(s.target_orientation),
        s.target_position[1] - u * l3 * math.sin(s.target_orientation),
    )
    bar = Rect(c, 0.04, 0.08, s.target_orientation + math.pi / 2)
    return replace(s, obstacles=(*s.obstacles[:2], bar))


def kind(s: Scenario) -> str:
    """Kind: "feasible" when free arm configurations with the gripper at the target exist, else why not."""
    g = fallback.goal_manifold(s)
    return {
        int(lib.OVF_GOAL_OK): "feasible",
        int(lib.OVF_GOAL_OUT_OF_REACH): "out of reach",
        int(lib.OVF_GOAL_LINK3): "link 3 blocked",
        int(lib.OVF_GOAL_RANGES): "outside joint ranges",
        int(lib.OVF_GOAL_COLLIDES): "goal collides",
    }[int(g.status)]


def _valid(s: Scenario) -> bool:
    """A start that is free and inside the joint ranges."""
    try:
        scenario.check_geometry(s)
    except UsageError:
        return False
    return True


def scenarios(base: Scenario, n: int, seed: int = 2026) -> list[Scenario]:
    """n random variants of the base scenario (same system and OVF coefficients), fixed by the seed:
    round(n INFEASIBLE_SHARE) infeasible by construction (spread evenly), the others with a free
    arm configuration at the target (solvable in principle, not necessarily by every planner)."""
    rng = random.Random(seed)
    bad = round(n * INFEASIBLE_SHARE)
    every = n // bad if bad else n + 1
    out: list[Scenario] = []
    while len(out) < n:
        s = _variant(rng, base)
        if not _valid(s) or kind(s) != "feasible":
            continue
        i = len(out)
        if bad and i % every == every - 1 and i // every < bad:
            s = (_out_of_reach if (i // every) % 2 == 0 else _link3_blocked)(rng, s)
            if not _valid(s) or kind(s) == "feasible":
                continue
        out.append(replace(s, source=f"generated[{i}]"))
    return out
