"""Planner defaults in one place: output rate, tolerances, steps and the gain-scale search ladder."""

from __future__ import annotations

import math

from host._shared import lib

# The firmware's default control rate (Hz, firmware/traj.h): the default uniform rate of the CSV output.
DEFAULT_RATE_HZ = float(lib.TRAJ_DEFAULT_RATE_HZ)

# Termination tolerances of the planning loop (well below Table 2's reference
# column: X 0.0008 m, Y 0.0018 m, psi 0.1319 deg).
TOL_POSITION = 1e-4  # m
TOL_ORIENTATION = math.radians(0.01)  # rad

# Kinematic limit (default mode): largest gripper displacement and largest
# gripper/joint rotation per integration step; see docs/planner.md.
STEP_POSITION = 1e-3  # m
STEP_ANGLE = 2e-3  # rad

# Joint ranges in the OVF field: within this distance (rad) of an end of its
# range a joint's rate towards that end is scaled down to zero at the end.
JOINT_BAND = 0.1

# Dynamic loop (eqs. 21-22-4): RK4 step and the default overall gain scale.
DYNAMIC_STEP = 5e-3  # s
DYNAMIC_GAIN_SCALE = 4e-4  # multiplies the printed g_v = 1

# Kinematic limit: budget of one attempt (steps at STEP_POSITION; finer
# steps get proportionally more) and the stall window (steps without a 1 %
# improvement of the distance to the target).
MAX_STEPS = 12000
STALL_STEPS = 3000

# Total integration steps of one search over all gamma sets and settings
# (a step budget, not a time limit, so the outcome is deterministic).
SEARCH_STEPS = 200_000

# Dynamic loop: budget and stall window in planning time (s), and its
# termination tolerances: the loop's joint-rate lag (time constants of
# M_eff / g_u up to 0.45 s) makes eqs. (12)-(13) chatter around the target
# at the 0.1 mm level, like the paper's own reference errors (Table 2).
DYNAMIC_MAX_TIME = 150.0
DYNAMIC_STALL_TIME = 20.0
DYNAMIC_TOL_POSITION = 5e-4  # m
DYNAMIC_TOL_ORIENTATION = math.radians(0.05)  # rad

# Free-floating simulation of the smoothed reference: feedback gain (1/s) of
# the gripper pose error added to the reference velocity (eq. 23 form).
FOLLOW_GAIN = 20.0
# Largest internal RK4 interval of that simulation (s); lower output rates
# are sub-stepped. The simulated gripper must stay within FOLLOW_TOLERANCE
# (m; orientation weighted by ORIENTATION_WEIGHT) of the reference.
FOLLOW_MAX_STEP = 0.01
FOLLOW_TOLERANCE = 1e-6
# Where the simulation departs from the reference by more than the tolerance
# (fast or sharply curved stretches), it is run again with this largest step (s).
FOLLOW_FINE_STEP = 0.0025

# Smoothing of the planned path: width (m of arc length) of the Gaussian
# applied along the path, and the metre-per-radian weight of orientation in
# arc length (about the length of link 3's lever).
SMOOTHING_SIGMA = 0.01
ORIENTATION_WEIGHT = 0.1

# The goal manifold (host/chelper/goal.c): chaser orientations at which the
# arm configurations with the gripper at the target are checked before any
# search (a target no free configuration reaches is refused at once).
GOAL_GRID = 720

# Fallback planner (host/chelper/fallback.c): RRT-Connect under zero momentum.
# Seed of the first run (the next seeds follow, with what is left of the one
# step budget, when the smoothed reference of a path fails), the step budget
# in tree edges over all runs, at most FALLBACK_SEEDS runs, the node capacity
# of both trees, edge length and checked sub-step (rad in joint space), the
# fraction of the start tree's samples that are goal configurations, the
# gripper offset (m) the straight approach to the goal closes and its step, shortcut
# attempts, the goal configurations rooting the second tree, the share of
# task steps, the goal configurations ranked for the roots, and the row
# capacity of one path.
FALLBACK_SEED = 1
FALLBACK_SEEDS = 8
FALLBACK_ITERATIONS = 24_000
FALLBACK_NODES = 20_000
FALLBACK_STEP = 0.2
FALLBACK_SUB_STEP = 0.02
FALLBACK_GOAL_BIAS = 0.1
FALLBACK_CONNECT_RADIUS = 0.25
FALLBACK_SHORTCUTS = 60
FALLBACK_GOAL_ROOTS = 32
FALLBACK_GOAL_SPACING = 30  # roots every 30th free grid orientation (15 deg), nearest the start's first
FALLBACK_TASK_BIAS = 0.1  # share of the start tree's turns that are task steps (J_D^-1 towards the target)
FALLBACK_ROOT_CANDIDATES = (
    400  # goal configurations ranked by the chaser orientation a straight path arrives at
)
FALLBACK_COND_MAX = 100.0  # largest condition number of J_D along the path (OVF's paths: 10-55)
FALLBACK_GOAL_STEP = (5e-3, 1e-2)  # m, rad: the steering's largest gripper step, as fine as an edge's check
FALLBACK_PATH_ROWS = 100_000
# Joint cycles at a meeting of the trees (the chaser turns by the holonomy of a closed joint
# path): at most this many traversals of a cycle whose radius (rad in joint space) the secant
# starts from and keeps below 1.5 times, closing the chaser-orientation gap to the tolerance (rad).
FALLBACK_CYCLE_ROUNDS = 8
FALLBACK_CYCLE_RADIUS = 0.6
FALLBACK_CYCLE_TOL = 1e-6
