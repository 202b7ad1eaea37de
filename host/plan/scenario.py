"""Loads and validates a scenario TOML file: chaser, links, initial state, target, obstacles, OVF."""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.dynamics import Link, Params, Rect
from host.errors import UsageError
from host.plan import collision, config

# The OVF coefficients in the paper's names (section 4.2), in eq. order.
OVF_KEYS = (
    "gA1",
    "gA2",
    "gA3",
    "gA4",
    "gA5",
    "da",
    "gP",
    "d0",
    "gw",
    "gh",
    "dv",
    "gR1",
    "gR2",
    "gR3",
    "gv",
    "gu",
)
# Coefficients that must be > 0 (the others must be >= 0).
_OVF_POSITIVE = {"gA1", "d0", "gv", "gu"}
MODES = ("auto", "kinematic", "dynamic")
NO_RANGES = ((-math.inf, math.inf),) * 3
NO_RATES = (math.inf, math.inf, math.inf)


# A link of Table 1 and a rectangle Gamma_i are the shared model's own types.
LinkSpec = Link
Obstacle = Rect


@dataclass(frozen=True)
class Scenario:
    """Everything one planning problem needs, in SI units and radians."""

    source: str
    chaser_mass: float
    chaser_inertia: float
    mount: tuple[float, float]
    links: tuple[LinkSpec, LinkSpec, LinkSpec]
    q0: tuple[float, float, float, float, float, float]  # x_ch, y_ch, psi_ch, theta1..3
    target_position: tuple[float, float]
    target_orientation: float
    obstacles: tuple[Obstacle, ...]
    ovf: dict[str, float]
    duration: float
    mode: str = "auto"
    margin: float = 0.0
    tol_position: float = config.TOL_POSITION
    tol_orientation: float = config.TOL_ORIENTATION
    widths: tuple[float, float, float] = (0.0, 0.0, 0.0)  # m, link capsule diameters
    chaser_size: tuple[float, float] = (0.0, 0.0)  # m, chaser body rectangle (0: none)
    joint_ranges: tuple[tuple[float, float], ...] = NO_RANGES  # rad, [lo, hi] of joints 1..3
    joint_rates: tuple[float, float, float] = NO_RATES  # rad/s, largest |theta_dot| of joints 1..3

    def params(self) -> Params:
        """The chaser and its arm as the shared dynamics' model parameters."""
        return Params(mass=self.chaser_mass, inertia=self.chaser_inertia, mount=self.mount, links=self.links)

    def model(self) -> collision.Model:
        """The collision model: obstacles, capsule widths, chaser body, margin."""
        return collision.Model(self.obstacles, self.widths, self.chaser_size, self.margin)

    @property
    def uses_shape(self) -> bool:
        """True when the scenario gives link widths or a chaser body (the summary then lists every kind)."""
        return any(w > 0.0 for w in self.widths) or self.model().has_body


class _Table:
    """A TOML table being read: remembers its dotted name and which keys were used."""

    def __init__(self, where: str, name: str, data: Any) -> None:
        self.where = where
        self.name = name
        if not isinstance(data, dict):
            self.fail(name, "expected a table", data)
        self.data: dict[str, Any] = data
        self.used: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def fail(self, key: str, expected: str, got: Any = None) -> None:
        shown = "" if got is None else f", got {_show(got)}"
        raise UsageError(f"{self.where}: {key}: {expected}{shown}")

    def raw(self, key: str, required: bool = True, expected: str = "a value") -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                self.fail(self.key(key), f"missing, expected {expected}")
            return None
        return self.data[key]

    def number(self, key: str, what: str, *, positive: bool = False, nonneg: bool = False) -> float:
        bound = " > 0" if positive else (" >= 0" if nonneg else "")
        value = self.raw(key, expected=f"a number{bound} ({what})")
        return _number(self, self.key(key), value, what, positive=positive, nonneg=nonneg)

    def vector(self, key: str, n: int, what: str) -> tuple[float, ...]:
        value = self.raw(key, expected=f"an array of {n} numbers ({what})")
        name = self.key(key)
        if not isinstance(value, list) or len(value) != n:
            self.fail(name, f"expected an array of {n} numbers ({what})", value)
        return tuple(_number(self, f"{name}[{i}]", v, what) for i, v in enumerate(value))

    def table(self, key: str) -> _Table:
        return _Table(self.where, self.key(key), self.raw(key, expected=f"a [{self.key(key)}] table"))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            allowed = ", ".join(sorted(self.used))
            self.fail(self.key(unknown[0]), f"unknown key (expected one of: {allowed})")


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _number(
    t: _Table, name: str, value: Any, what: str, *, positive: bool = False, nonneg: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        t.fail(name, f"expected a number ({what})", value)
    try:
        x = float(value)
    except OverflowError:
        t.fail(name, f"expected a finite number ({what}); this integer is too large")
    if not math.isfinite(x):
        t.fail(name, f"expected a finite number ({what})", value)
    if positive and not x > 0.0:
        t.fail(name, f"expected a number > 0 ({what})", value)
    if nonneg and not x >= 0.0:
        t.fail(name, f"expected a number >= 0 ({what})", value)
    return x


def _pair(v: tuple[float, ...]) -> tuple[float, float]:
    return (v[0], v[1])


def _chaser(top: _Table) -> tuple[float, float, tuple[float, float], tuple[float, float]]:
    chaser = top.table("chaser")
    mass = chaser.number("mass", "kg", positive=True)
    inertia = chaser.number("inertia", "kg m^2", positive=True)
    mount = _pair(chaser.vector("mount", 2, "m, mounting point in the chaser frame"))
    size = (0.0, 0.0)
    if "size" in chaser.data:
        size = _pair(chaser.vector("size", 2, "m, [w, h] of the chaser body, centred on its CoM"))
        if not (size[0] > 0.0 and size[1] > 0.0):
            chaser.fail(
                chaser.key("size"), "expected two numbers > 0 (m, [w, h] of the chaser body)", list(size)
            )
    chaser.used.add("size")
    chaser.finish()
    return mass, inertia, mount, size


def _tables(top: _Table, key: str, expected: str, required: bool = True) -> list[Any]:
    """An array of tables ([[key]]); empty when optional and absent."""
    raw = top.raw(key, required=required, expected=expected)
    if raw is None:
        return []
    if not isinstance(raw, list) or not all(isinstance(x, dict) for x in raw):
        top.fail(key, f"expected an array of {expected}", raw)
    return list(raw)


@dataclass(frozen=True)
class _Arm:
    links: tuple[LinkSpec, LinkSpec, LinkSpec]
    widths: tuple[float, float, float]
    ranges: tuple[tuple[float, float], ...]
    rates: tuple[float, float, float]


def _joint_range(lt: _Table) -> tuple[float, float]:
    """The optional joint_range_deg = [lo, hi] of one link's joint, in rad."""
    lt.used.add("joint_range_deg")
    if "joint_range_deg" not in lt.data:
        return (-math.inf, math.inf)
    lo, hi = lt.vector("joint_range_deg", 2, "deg, [lo, hi] of the joint driving this link")
    if not lo < hi:
        lt.fail(lt.key("joint_range_deg"), "expected [lo, hi] with lo < hi (deg)", [lo, hi])
    return (math.radians(lo), math.radians(hi))


def _links(top: _Table) -> _Arm:
    raw_links = _tables(top, "links", "three [[links]] tables (base outwards)")
    if len(raw_links) != 3:
        top.fail("links", f"expected exactly 3 [[links]] tables (base outwards), got {len(raw_links)}")
    links: list[LinkSpec] = []
    widths: list[float] = []
    ranges: list[tuple[float, float]] = []
    rates: list[float] = []
    for i, raw in enumerate(raw_links):
        lt = _Table(top.where, f"links[{i}]", raw)
        links.append(
            LinkSpec(
                length=lt.number("length", "m", positive=True),
                mass=lt.number("mass", "kg", positive=True),
                com=_pair(lt.vector("com", 2, "m, in the link frame")),
                inertia=lt.number("inertia", "kg m^2", positive=True),
            )
        )
        widths.append(lt.number("width", "m, capsule diameter", nonneg=True) if "width" in lt.data else 0.0)
        ranges.append(_joint_range(lt))
        rate = math.inf
        if "joint_rate_max_deg_s" in lt.data:
            rate = math.radians(lt.number("joint_rate_max_deg_s", "deg/s", positive=True))
        rates.append(rate)
        lt.used |= {"width", "joint_rate_max_deg_s"}
        lt.finish()
    return _Arm(
        (links[0], links[1], links[2]),
        (widths[0], widths[1], widths[2]),
        tuple(ranges),
        (rates[0], rates[1], rates[2]),
    )


def _initial(top: _Table) -> tuple[float, float, float, float, float, float]:
    initial = top.table("initial")
    pos = initial.vector("chaser_position", 2, "m")
    psi_ch = math.radians(initial.number("chaser_orientation_deg", "deg"))
    joints = tuple(math.radians(a) for a in initial.vector("joints_deg", 3, "deg"))
    initial.finish()
    return (pos[0], pos[1], psi_ch, joints[0], joints[1], joints[2])


def _target(top: _Table) -> tuple[tuple[float, float], float]:
    target = top.table("target")
    tpos = _pair(target.vector("position", 2, "m"))
    tpsi = math.radians(target.number("orientation_deg", "deg"))
    target.finish()
    return tpos, tpsi


def _obstacles(top: _Table) -> tuple[Obstacle, ...]:
    raw_obs = _tables(top, "obstacles", "[[obstacles]] tables", required=False)
    if len(raw_obs) > 8:
        top.fail("obstacles", f"expected at most 8 obstacles, got {len(raw_obs)}")
    obstacles: list[Obstacle] = []
    for i, raw in enumerate(raw_obs):
        ot = _Table(top.where, f"obstacles[{i}]", raw)
        obstacles.append(
            Obstacle(
                center=_pair(ot.vector("center", 2, "m")),
                width=ot.number("width", "m", positive=True),
                height=ot.number("height", "m", positive=True),
                # Optional: an obstacle without it is axis-aligned.
                angle=math.radians(ot.number("orientation_deg", "deg"))
                if "orientation_deg" in ot.data
                else 0.0,
            )
        )
        ot.used.add("orientation_deg")
        ot.finish()
    return tuple(obstacles)


def _ovf(top: _Table) -> dict[str, float]:
    ovf_t = top.table("ovf")
    ovf: dict[str, float] = {}
    for key in OVF_KEYS:
        ovf[key] = ovf_t.number(
            key,
            "OVF coefficient, section 4.2",
            positive=key in _OVF_POSITIVE,
            nonneg=key not in _OVF_POSITIVE,
        )
    ovf_t.finish()
    return ovf


def _duration(top: _Table) -> float:
    traj = top.table("trajectory")
    duration = traj.number("duration", "s, t_f", positive=True)
    traj.finish()
    return duration


def _planner(top: _Table) -> dict[str, Any]:
    """The optional [planner] table: the Scenario fields it sets (absent keys keep their defaults)."""
    out: dict[str, Any] = {}
    if "planner" not in top.data:
        top.used.add("planner")
        return out
    pl = top.table("planner")
    if "mode" in pl.data:
        mode = pl.raw("mode")
        if mode not in MODES:
            pl.fail(pl.key("mode"), f"expected one of {', '.join(repr(m) for m in MODES)}", mode)
        out["mode"] = str(mode)
    if "margin" in pl.data:
        out["margin"] = pl.number("margin", "m, safety margin around the obstacles", nonneg=True)
    if "tolerance_position" in pl.data:
        out["tol_position"] = pl.number("tolerance_position", "m", positive=True)
    if "tolerance_orientation_deg" in pl.data:
        out["tol_orientation"] = math.radians(pl.number("tolerance_orientation_deg", "deg", positive=True))
    pl.used |= {"mode", "margin", "tolerance_position", "tolerance_orientation_deg"}
    pl.finish()
    return out


def parse(data: dict[str, Any], where: str) -> Scenario:
    """Validates the parsed TOML document; raises UsageError naming the first bad key."""
    top = _Table(where, "", data)
    mass, inertia, mount, size = _chaser(top)
    arm = _links(top)
    q0 = _initial(top)
    tpos, tpsi = _target(top)
    obstacles = _obstacles(top)
    ovf = _ovf(top)
    duration = _duration(top)
    planner = _planner(top)
    top.finish()
    return Scenario(
        source=where,
        chaser_mass=mass,
        chaser_inertia=inertia,
        mount=mount,
        links=arm.links,
        q0=q0,
        target_position=tpos,
        target_orientation=tpsi,
        obstacles=obstacles,
        ovf=ovf,
        duration=duration,
        widths=arm.widths,
        chaser_size=size,
        joint_ranges=arm.ranges,
        joint_rates=arm.rates,
        **planner,
    )


def load(path: str | Path) -> Scenario:
    """Reads, parses and validates a scenario file (geometry checks included)."""
    where = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise UsageError(f"{where}: no such scenario file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"{where}: cannot read the scenario file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"{where}: not valid TOML: {exc}") from None
    except RecursionError:
        raise UsageError(f"{where}: not a scenario: arrays or tables nested too deeply") from None
    except ValueError as exc:  # e.g. an integer with more digits than Python converts
        raise UsageError(f"{where}: not valid TOML: {exc}") from None
    scenario = parse(data, where)
    check_geometry(scenario)
    return scenario


def check_geometry(s: Scenario) -> None:
    """The start must be collision-free (every kind of the collision model) and inside the joint ranges."""
    for j, ((lo, hi), theta) in enumerate(zip(s.joint_ranges, s.q0[3:], strict=True)):
        if not lo <= theta <= hi:
            raise UsageError(
                f"{s.source}: initial.joints_deg[{j}]: {math.degrees(theta):g} deg lies outside "
                f"links[{j}].joint_range_deg [{math.degrees(lo):g}, {math.degrees(hi):g}]"
            )
    model = s.model()
    c = collision.path_clearances(s.params(), model, s.q0)
    kind = c.collision(model)
    if kind is None:
        return
    if kind == collision.OBSTACLE:
        raise UsageError(
            f"{s.source}: obstacles[{c.obstacle[kind]}]: the arm at [initial] touches or lies inside this "
            f"obstacle (clearance {c.value[kind]:.4f} m, margin {s.margin:g} m); the start must be "
            "collision-free"
        )
    raise UsageError(
        f"{s.source}: [initial]: {collision.KINDS[kind]} collision at the start, {c.describe(kind, model)}; "
        "the start must be collision-free"
    )
