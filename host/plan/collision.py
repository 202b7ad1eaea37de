"""The planner's collision model (C core: host/chelper/clearance.c): capsule links, chaser body, kinds."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from host._shared import ffi, lib
from host.dynamics import Params, Rect

Array = npt.NDArray[np.float64]

# The kinds of ovf_kind (C enum order), as the summary and the messages name them.
KINDS = ("link-obstacle", "self (links 1-3)", "link-chaser body", "chaser body-obstacle")
OBSTACLE, SELF, CHASER, BODY = (
    int(lib.OVF_KIND_OBSTACLE),
    int(lib.OVF_KIND_SELF),
    int(lib.OVF_KIND_CHASER),
    int(lib.OVF_KIND_BODY),
)
NONE = 1e300  # the C core's "no clearance of that kind"


@dataclass(frozen=True)
class Model:
    """What may not touch what: obstacles, capsule widths, the chaser body and the margin."""

    obstacles: tuple[Rect, ...]
    widths: tuple[float, float, float] = (0.0, 0.0, 0.0)
    chaser_size: tuple[float, float] = (0.0, 0.0)
    margin: float = 0.0

    def fill_c(self, shape: Any) -> None:
        """Writes this model into an ovf_shape."""
        shape.n_obstacles = len(self.obstacles)
        for i, o in enumerate(self.obstacles):
            o.fill_c(shape.obstacles[i])
        shape.width = list(self.widths)
        shape.chaser_size = list(self.chaser_size)
        shape.margin = self.margin

    def to_c(self) -> Any:
        shape = ffi.new("ovf_shape *")
        self.fill_c(shape)
        return shape

    def limit(self, kind: int) -> float:
        """Clearance at or below which a kind is a collision."""
        return self.margin if kind in (OBSTACLE, BODY) else 0.0

    @property
    def has_body(self) -> bool:
        return self.chaser_size[0] > 0.0 and self.chaser_size[1] > 0.0

    def active(self) -> tuple[int, ...]:
        """The kinds this model can check (the chaser's only with a body, obstacles' only with obstacles)."""
        kinds = [SELF]
        if self.obstacles:
            kinds.insert(0, OBSTACLE)
        if self.has_body:
            kinds.append(CHASER)
            if self.obstacles:
                kinds.append(BODY)
        return tuple(kinds)


@dataclass(frozen=True)
class Clearances:
    """Smallest surface distance per kind (m, inf: none), with the obstacle, link and row where it occurs."""

    value: tuple[float, ...]
    obstacle: tuple[int, ...]
    link: tuple[int, ...]
    row: tuple[int, ...]

    @staticmethod
    def from_c(c: Any) -> Clearances:
        n = len(KINDS)
        return Clearances(
            value=tuple(float(c.clearance[k]) if c.clearance[k] < NONE else float("inf") for k in range(n)),
            obstacle=tuple(int(c.obstacle[k]) for k in range(n)),
            link=tuple(int(c.link[k]) for k in range(n)),
            row=tuple(int(c.row[k]) for k in range(n)),
        )

    def collision(self, model: Model) -> int | None:
        """The first kind in collision, None when clear."""
        for k in range(len(KINDS)):
            if self.value[k] <= model.limit(k):
                return k
        return None

    def where(self, kind: int) -> str:
        """The parts involved in the closest approach of one kind, in the scenario's names."""
        obstacle, link = self.obstacle[kind], self.link[kind]
        if kind == OBSTACLE:
            return f"link {link} and obstacles[{obstacle}]"
        if kind == SELF:
            return "links 1 and 3"
        if kind == CHASER:
            return f"link {link} and the chaser body"
        return f"the chaser body and obstacles[{obstacle}]"

    def describe(self, kind: int, model: Model) -> str:
        """One phrase: which parts, the clearance and its limit."""
        limit = model.limit(kind)
        bound = f"margin {limit:g} m" if limit > 0.0 else "they may not touch"
        return f"{self.where(kind)}: clearance {self.value[kind]:.4f} m ({bound})"


def path_clearances(params: Params, model: Model, q_rows: npt.ArrayLike) -> Clearances:
    """Clearances per kind over the rows of q (n x 6)."""
    qa = np.ascontiguousarray(q_rows, dtype=np.float64).reshape(-1, 6)
    c = ffi.new("ovf_clearances *")
    lib.ovf_path_clearances(params.c, model.to_c(), ffi.from_buffer("double[]", qa), len(qa), c)
    return Clearances.from_c(c)


def clearance_to(params: Params, q: npt.ArrayLike, obstacle: Rect) -> float:
    """Smallest distance between the three link segments at q and one obstacle."""
    return path_clearances(params, Model((obstacle,)), q).value[OBSTACLE]


def point_distance(x: tuple[float, float], obstacle: Rect) -> float:
    """Distance from point x to the filled rectangle (0 inside)."""
    on_seg, on_rect = ffi.new("double[2]"), ffi.new("double[2]")
    return float(lib.ffd_segment_rect_closest(list(x), list(x), obstacle.to_c(), on_seg, on_rect))
