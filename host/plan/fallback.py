"""Typed wrapper over the fallback planner (host/chelper/fallback.c): RRT-Connect under zero momentum."""

from __future__ import annotations

from typing import Any

import numpy as np

from host._shared import ffi, lib
from host.plan import collision, config, ovf
from host.plan.scenario import Scenario
from host.plan.simulate import gripper_poses

# The goal-region steering moves the gripper by at most FALLBACK_GOAL_STEP (m, rad) per checked state.
SETTING = ovf.Setting(
    "fallback", 1.0, config.DYNAMIC_STEP, config.FALLBACK_GOAL_STEP[0], config.FALLBACK_GOAL_STEP[1]
)


def c_config(seed: int, iterations: int) -> object:
    """The ovf_rrt_config of one run."""
    cfg = ffi.new("ovf_rrt_config *")
    cfg.seed = seed
    cfg.max_iterations = iterations
    cfg.max_nodes = config.FALLBACK_NODES
    cfg.step = config.FALLBACK_STEP
    cfg.sub_step = config.FALLBACK_SUB_STEP
    cfg.goal_bias = config.FALLBACK_GOAL_BIAS
    cfg.connect_radius = config.FALLBACK_CONNECT_RADIUS
    cfg.shortcuts = config.FALLBACK_SHORTCUTS
    cfg.goal_grid = config.GOAL_GRID
    cfg.goal_roots = config.FALLBACK_GOAL_ROOTS
    cfg.goal_spacing = config.FALLBACK_GOAL_SPACING
    cfg.cond_max = config.FALLBACK_COND_MAX
    cfg.task_bias = config.FALLBACK_TASK_BIAS
    cfg.root_candidates = config.FALLBACK_ROOT_CANDIDATES
    cfg.cycle_rounds = config.FALLBACK_CYCLE_ROUNDS
    cfg.cycle_radius = config.FALLBACK_CYCLE_RADIUS
    cfg.cycle_tol = config.FALLBACK_CYCLE_TOL
    return cfg


def goal_manifold(s: Scenario) -> Any:
    """The ovf_goal_result of the scenario: free arm configurations with the gripper at the target."""
    pr = ovf.make_problem(s, SETTING, 0, 0)
    res = ffi.new("ovf_goal_result *")
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    lib.ovf_goal_configs(pr, ffi.from_buffer("double[]", q0), config.GOAL_GRID, 1, ffi.NULL, 0, res)
    return res


def infeasible(s: Scenario, goal: Any = None) -> str:
    """Why no planner can reach the target (empty when free configurations at the target exist).

    Zero momentum keeps the system's centre of mass fixed, so the arm configurations with the
    gripper at the target form one curve (over the chaser orientation); it is checked before
    any search."""
    g = goal if goal is not None else goal_manifold(s)
    status = int(g.status)
    if status == lib.OVF_GOAL_OUT_OF_REACH:
        return (
            f"the target is out of reach from any chaser pose: zero momentum keeps the system's centre "
            f"of mass fixed, and joint 3 would have to lie {g.need:.3f} m from it, outside the "
            f"[{g.reach_min:.3f}, {g.reach_max:.3f}] m the chaser and links 1-2 can reach"
        )
    if status == lib.OVF_GOAL_LINK3:
        return (
            f"link 3, fixed by the target pose, comes within {g.link3_clearance:.4f} m of "
            f"obstacles[{g.obstacle}] (limit: half its width + margin): move or turn the target"
        )
    if status == lib.OVF_GOAL_RANGES:
        return (
            f"no arm configuration with the gripper at the target lies inside the joint ranges "
            f"(checked at {config.GOAL_GRID} chaser orientations; joint {g.joint} is most often "
            f"outside links[{g.joint - 1}].joint_range_deg)"
        )
    if status == lib.OVF_GOAL_COLLIDES:
        return (
            f"every arm configuration with the gripper at the target collides "
            f"({g.in_range} inside the joint ranges at {config.GOAL_GRID} chaser orientations; "
            f"most often {collision.KINDS[int(g.kind)]})"
        )
    return ""


def run(
    s: Scenario, seed: int = config.FALLBACK_SEED, iterations: int = config.FALLBACK_ITERATIONS
) -> ovf.Attempt:
    """One run of the fallback planner from the scenario's initial state, as an attempt of the search."""
    pr = ovf.make_problem(s, SETTING, 0, 0)
    nodes = np.empty((config.FALLBACK_NODES, 6), dtype=np.float64)
    work = np.empty((config.FALLBACK_NODES, 6), dtype=np.float64)
    parent = ffi.new("int[]", config.FALLBACK_NODES)
    chain = ffi.new("int[]", config.FALLBACK_NODES)
    path = np.empty((config.FALLBACK_PATH_ROWS, 9), dtype=np.float64)
    res = ffi.new("ovf_rrt_result *")
    q0 = np.ascontiguousarray(s.q0, dtype=np.float64)
    lib.ovf_rrt_plan(
        pr,
        c_config(seed, iterations),
        ffi.from_buffer("double[]", q0),
        ffi.from_buffer("double[]", nodes),
        parent,
        chain,
        ffi.from_buffer("double[]", work),
        ffi.from_buffer("double[]", path),
        config.FALLBACK_PATH_ROWS,
        res,
    )
    reached = res.outcome == lib.OVF_REACHED
    rows = path[: res.rows].copy() if reached else nodes[res.best_node : res.best_node + 1].copy()
    if not reached:
        # The best attempt: the tree's branch nearest to the target.
        rows = _branch(s, nodes, parent, int(res.best_node)) if res.nodes > 0 else rows
    final = rows[-1, 6:9] if rows.shape[1] == 9 else np.zeros(3)
    err = (
        s.target_position[0] - float(final[0]),
        s.target_position[1] - float(final[1]),
        float(np.angle(np.exp(1j * (s.target_orientation - float(final[2]))))),
    )
    clear = (
        collision.Clearances.from_c(res.clear)
        if reached
        else collision.path_clearances(s.params(), s.model(), rows[:, :6])
    )
    return ovf.Attempt(
        z=0,
        gamma=(),
        setting=ovf.Setting(
            "fallback",
            1.0,
            config.DYNAMIC_STEP,
            config.STEP_POSITION,
            config.STEP_ANGLE,
            seed=seed,
            detail=(
                f"{res.iterations} edges, {res.nodes} nodes, {res.connections} meetings "
                f"({res.cycles} closed by a joint cycle), "
                f"{res.waypoints} waypoints"
            ),
            iterations=int(res.iterations),
        ),
        outcome=int(res.outcome),
        steps=max(0, len(rows) - 1),
        path=rows,
        min_clearance=clear.value[collision.OBSTACLE],
        best_pos_err=float(res.best_pos_err) if not reached else float(np.hypot(err[0], err[1])),
        best_psi_err=abs(err[2]),
        final_err=err,
        plan_time=0.0,
        clearances=clear,
        collision_kind=None,
        why=_unreachable(s, res) if res.outcome == lib.OVF_INFEASIBLE else "",
    )


def _unreachable(s: Scenario, res: Any) -> str:
    """Why the fallback refused before any search: the goal manifold, else the dynamic singularity."""
    why = infeasible(s, res.goal)
    if why:
        return why
    return (
        f"each of the {res.goals_apart} free arm configurations with the gripper at the target checked "
        f"lies across a dynamic singularity from the start (det J_D of the other sign) or has "
        f"cond(J_D) > {config.FALLBACK_COND_MAX:g}: every joint path to one passes a configuration "
        f"where J_D, by which the reference is flown, cannot be inverted"
    )


def _branch(s: Scenario, nodes: np.ndarray, parent: object, node: int) -> np.ndarray:
    """Rows (q, pose) of the tree's nodes from the root to `node`."""
    chain = []
    i = node
    while i >= 0:
        chain.append(i)
        i = int(parent[i])  # type: ignore[index]
    q = nodes[chain[::-1]]
    return np.hstack((q, gripper_poses(s, q)))
