"""What the roots reached from many anchors say: distinct solutions, their costs and types,
how they are related (mirror-image twins, 2 pi windings), and the shape of a zero curve."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from ._schema import solution_record

# A root is verified when a fresh evaluation of its residual has at most this 2-norm.
RESIDUAL_TOL = 1e-10
# Two roots are one solution when their unknown vectors agree to this relative tolerance.
SAME_ROOT_RTOL = 1e-6


def residual_text(norm: float) -> str:
    """A residual norm as printed in tables: the measured value to two digits, or
    "< 1e-16" below 1e-16 (where float64 rounding decides, and an exact 0.0 says nothing
    more)."""
    if norm != norm:
        return "nan"
    return "< 1e-16" if norm < 1e-16 else f"{norm:.1e}"


@dataclasses.dataclass
class Solution:
    """One distinct root of the residual, i.e. one extremal motion.

    **Attributes:**

    - `w`: the unknowns (for a docking problem q_dot(0), multipliers, t_f), float64 `(N,)`.
    - `t_f`: the final time (`problem.final_time`; NaN for a problem without one).
    - `cost`: the performance measure of its motion (`problem.cost`).
    - `q_f`: the configuration at t_f (`problem.configuration`), `(n,)`.
    - `residual`: ||F(w)||_2 from a fresh evaluation.
    - `count`: how many anchors' curves reached it.
    - `kind`: "minimum", "saddle", "maximum" or "degenerate" (second-order check of the cost
        on the constraint set), or "unchecked" (`classify=False`, or a problem without a
        second-order test).
    - `anchors`: indices of the anchors that reached it.
    - `related`: `(index, relation)` pairs naming other solutions in the same report that
        are its mirror-image twin ("mirror": same t_f and cost, a different motion) or differ
        from it by whole turns of some joint angles ("winding").
    """

    w: np.ndarray
    t_f: float
    cost: float
    q_f: np.ndarray
    residual: float
    count: int
    kind: str = "unchecked"
    anchors: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))
    related: list = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The solution record of the output schema (`docs/schema.json`): `t_f` (None
        without a final time), `cost`, `q_f`, `w`, `count`, `residual`, `kind`,
        `related`."""
        return solution_record(self)


def distinct_roots(ws: np.ndarray, rtol: float = SAME_ROOT_RTOL) -> list[np.ndarray]:
    """Groups roots that agree to `rtol` (relative to their size).

    **Arguments:**

    - `ws`: `(K, N)` roots.

    **Returns:** a list of index arrays into `ws`, one per distinct root, largest first.
    """
    groups: list[list[int]] = []
    reps: list[np.ndarray] = []
    for i, w in enumerate(ws):
        for g, rep in enumerate(reps):
            if np.linalg.norm(w - rep) <= rtol * (1 + np.linalg.norm(rep)):
                groups[g].append(i)
                break
        else:
            groups.append([i])
            reps.append(w)
    groups.sort(key=len, reverse=True)
    return [np.asarray(g, int) for g in groups]


def _same_time(a: float, b: float, rtol: float) -> bool:
    # Problems without a final time (NaN) compare as sharing it.
    if math.isnan(a) and math.isnan(b):
        return True
    return math.isclose(a, b, rel_tol=rtol, abs_tol=rtol)


def relate(solutions: list[Solution], angular, rtol: float = 1e-7) -> None:
    """Fills `Solution.related` in place.

    Two solutions are "winding" relatives when they share t_f and their configurations
    `q_f` differ only by multiples of 2 pi in the angular coordinates, and "mirror" twins
    when they share a (finite) t_f and cost but are otherwise different motions (for the
    paper's arm with L1 = L2, exchanging theta1 and theta2). Solutions of a problem without
    a final time (NaN) share one, and are never mirror twins.

    **Arguments:**

    - `solutions`: the distinct solutions of one problem.
    - `angular`: which entries of `q_f` are angles, a boolean sequence (`problem.angles`).
    - `rtol`: the tolerance on t_f and cost.
    """
    angular = np.asarray(angular, bool)
    for sol in solutions:
        sol.related = []
    for i, a in enumerate(solutions):
        for j, b in enumerate(solutions):
            if i == j or not _same_time(a.t_f, b.t_f, rtol):
                continue
            diff = b.q_f - a.q_f
            turns = diff[angular] / (2 * math.pi)
            linear_same = np.allclose(diff[~angular], 0, atol=1e-6 * (1 + np.abs(a.q_f).max()))
            winding = (
                linear_same
                and turns.size > 0
                and np.allclose(turns, np.round(turns), atol=1e-6)
                and np.any(np.round(turns) != 0)
            )
            if winding:
                a.related.append((j, "winding"))
            elif math.isfinite(a.t_f) and math.isclose(a.cost, b.cost, rel_tol=rtol, abs_tol=rtol):
                a.related.append((j, "mirror"))


def alpha_turning_points(alpha) -> np.ndarray:
    """Where alpha turns back along a zero curve: the points where continuation in alpha
    alone would have had to stop (the paper's Figure 7).

    **Arguments:**

    - `alpha`: alpha at the recorded points of one curve, in order, `(T,)`.

    **Returns:** the indices `(K,)` of the points where the steps in alpha change sign: a
    local maximum or minimum of alpha along the curve (steps of zero are passed over).
    """
    step = np.sign(np.diff(np.asarray(alpha, float)))
    moving = np.flatnonzero(step != 0)
    step = step[moving]
    return moving[1:][step[1:] != step[:-1]]


def alpha_turns(alpha) -> int:
    """How often alpha turns back along a zero curve: the number of
    `alpha_turning_points(alpha)`.

    **Arguments:**

    - `alpha`: alpha at the recorded points of one curve, in order, `(T,)`.

    **Returns:** the count, an `int`.
    """
    return int(alpha_turning_points(alpha).size)
