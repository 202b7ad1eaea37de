"""Typed numpy layer over the shared C free-floating dynamics (shared/ffd.h) bound through cffi."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.errors import DynamicsError

Array = npt.NDArray[np.float64]

_STATUS = {
    lib.FFD_SINGULAR: "singular matrix (the configuration is at or near a singularity)",
    lib.FFD_BAD_ARG: "argument out of range or non-physical parameter",
    lib.FFD_NONFINITE: "non-finite value in the inputs or the result",
}


def _check(status: int, what: str) -> None:
    if status != lib.FFD_OK:
        raise DynamicsError(f"{what}: {_STATUS.get(status, f'status {status}')}")


def _in(values: Any, n: int, name: str) -> Any:
    """A C double[n] view of `values` (copied to a contiguous float64 array)."""
    arr = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name} must have {n} elements, got {arr.size}")
    return ffi.from_buffer("double[]", arr)


def _out(n: int) -> tuple[Array, Any]:
    arr = np.zeros(n, dtype=np.float64)
    return arr, ffi.from_buffer("double[]", arr)


@dataclass(frozen=True)
class Link:
    """One manipulator link (Table 1): length m, mass kg, CoM m in the link frame, inertia kg m^2."""

    length: float
    mass: float
    com: tuple[float, float]
    inertia: float


@dataclass(frozen=True)
class Params:
    """The chaser and its 3-link arm; defaults are the paper's (section 4.1, Table 1)."""

    mass: float = 58.69
    inertia: float = 2.418
    mount: tuple[float, float] = (0.377, -0.001)
    links: tuple[Link, Link, Link] = (
        Link(0.45, 2.81, (0.136, -0.002), 0.0637),
        Link(0.45, 2.82, (0.134, -0.001), 0.0635),
        Link(0.31, 4.64, (0.151, 0.0), 0.0515),
    )
    _c: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        c = ffi.new("ffd_params *")
        c.mass, c.inertia = self.mass, self.inertia
        c.mount = list(self.mount)
        for i, link in enumerate(self.links):
            c.link[i].length = link.length
            c.link[i].mass = link.mass
            c.link[i].com = list(link.com)
            c.link[i].inertia = link.inertia
        _check(lib.ffd_params_check(c), "model parameters (masses, inertias, lengths must be finite and > 0)")
        object.__setattr__(self, "_c", c)

    @property
    def c(self) -> Any:
        """The C struct (ffd_params *) for direct calls into host._shared."""
        return self._c


@dataclass(frozen=True)
class Rect:
    """A rectangular obstacle: centre m, width/height m along its own axes, orientation rad."""

    center: tuple[float, float]
    width: float
    height: float
    angle: float = 0.0

    def fill_c(self, r: Any) -> None:
        """Writes this rectangle into an ffd_rect (e.g. an element of an ffd_rect array)."""
        r.center = list(self.center)
        r.width, r.height, r.angle = self.width, self.height, self.angle

    def to_c(self) -> Any:
        r = ffi.new("ffd_rect *")
        self.fill_c(r)
        return r


def joint_positions(p: Params, q: npt.ArrayLike) -> Array:
    """Kinematic pairs (4 x 2): mounting point, joint 2, joint 3, gripper (eq. 7)."""
    out, buf = _out(8)
    lib.ffd_joint_positions(p.c, _in(q, 6, "q"), buf)
    return out.reshape(4, 2)


def gripper_pose(p: Params, q: npt.ArrayLike) -> Array:
    """[x_g, y_g, psi_g] (eqs. 7-8)."""
    out, buf = _out(3)
    lib.ffd_gripper_pose(p.c, _in(q, 6, "q"), buf)
    return out


def system_com(p: Params, q: npt.ArrayLike) -> Array:
    out, buf = _out(2)
    lib.ffd_system_com(p.c, _in(q, 6, "q"), buf)
    return out


def mass_matrix(p: Params, q: npt.ArrayLike) -> Array:
    """Generalised inertia matrix M(q), 6 x 6 (eq. 6)."""
    out, buf = _out(36)
    lib.ffd_mass_matrix(p.c, _in(q, 6, "q"), buf)
    return out.reshape(6, 6)


def rk4_step(
    p: Params,
    q: npt.ArrayLike,
    qd: npt.ArrayLike,
    Q: npt.ArrayLike,
    h: float,
) -> tuple[Array, Array]:
    """One RK4 step of eq. (4) with Q constant; returns the new (q, qd)."""
    qn = np.array(q, dtype=np.float64).reshape(6)
    vn = np.array(qd, dtype=np.float64).reshape(6)
    st = lib.ffd_rk4_step(
        p.c, ffi.from_buffer("double[]", qn), ffi.from_buffer("double[]", vn), _in(Q, 6, "Q"), h
    )
    _check(st, "RK4 step")
    return qn, vn


def momentum(p: Params, q: npt.ArrayLike, qd: npt.ArrayLike) -> tuple[Array, float]:
    """Linear momentum (2) and angular momentum about the inertial origin."""
    lin, buf = _out(2)
    ang = ffi.new("double *")
    lib.ffd_momentum(p.c, _in(q, 6, "q"), _in(qd, 6, "qd"), buf, ang)
    return lin, float(ang[0])


def kinetic_energy(p: Params, q: npt.ArrayLike, qd: npt.ArrayLike) -> float:
    return float(lib.ffd_kinetic_energy(p.c, _in(q, 6, "q"), _in(qd, 6, "qd")))


def chaser_velocity(p: Params, q: npt.ArrayLike, dtheta: npt.ArrayLike) -> Array:
    """[vx, vy, omega] of the chaser that keeps zero momentum for joint rates dtheta."""
    out, buf = _out(3)
    _check(lib.ffd_chaser_velocity(p.c, _in(q, 6, "q"), _in(dtheta, 3, "dtheta"), buf), "chaser velocity")
    return out


def dynamic_jacobian(p: Params, q: npt.ArrayLike) -> Array:
    """J_D (3 x 3) of eq. (10)."""
    out, buf = _out(9)
    _check(lib.ffd_dynamic_jacobian(p.c, _in(q, 6, "q"), buf), "dynamic Jacobian")
    return out.reshape(3, 3)


def point_dynamic_jacobian(p: Params, q: npt.ArrayLike, link: int, s: float) -> Array:
    """Linear dynamic Jacobian (2 x 3) of the point s metres along link `link` (1..3), joints 1..link only."""
    out, buf = _out(6)
    _check(lib.ffd_point_dynamic_jacobian(p.c, _in(q, 6, "q"), link, s, buf), "point dynamic Jacobian")
    return out.reshape(2, 3)


def pinv_2xn(J: npt.ArrayLike, n: int) -> Array:
    """Moore-Penrose pseudo-inverse (3 x 2) of the leading 2 x n block of a 2 x 3 matrix."""
    out, buf = _out(6)
    _check(lib.ffd_pinv_2xn(_in(J, 6, "J"), n, buf), "pseudo-inverse")
    return out.reshape(3, 2)


def wrap_angle(a: npt.ArrayLike) -> Array:
    """Angles (scalar or array) wrapped to (-pi, pi] by ffd_wrap_angle: the project's one convention."""
    return np.asarray(np.vectorize(lib.ffd_wrap_angle, otypes=[np.float64])(np.asarray(a, dtype=np.float64)))


def cond3(A: npt.ArrayLike) -> float:
    """2-norm condition number of a 3 x 3 matrix (1e300 when singular)."""
    return float(lib.ffd_cond3(_in(A, 9, "A")))


def segment_rect_closest(a: npt.ArrayLike, b: npt.ArrayLike, rect: Rect) -> tuple[float, Array, Array]:
    """(distance, point on segment, point on rectangle); distance 0 when they intersect."""
    on_seg, seg_buf = _out(2)
    on_rect, rect_buf = _out(2)
    d = lib.ffd_segment_rect_closest(_in(a, 2, "a"), _in(b, 2, "b"), rect.to_c(), seg_buf, rect_buf)
    return float(d), on_seg, on_rect


def segment_rect_intersects(a: npt.ArrayLike, b: npt.ArrayLike, rect: Rect) -> bool:
    return bool(lib.ffd_segment_rect_intersects(_in(a, 2, "a"), _in(b, 2, "b"), rect.to_c()))


def point_in_rect(x: npt.ArrayLike, rect: Rect) -> bool:
    return bool(lib.ffd_point_in_rect(_in(x, 2, "x"), rect.to_c()))
