"""What the roots reached from many anchors say: distinct solutions, their costs and types,
and how they are related (mirror-image twins, 2 pi windings)."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np

# Two roots are one solution when their unknown vectors agree to this relative tolerance.
SAME_ROOT_RTOL = 1e-6


@dataclasses.dataclass
class Solution:
    """One distinct root of the residual, i.e. one extremal motion.

    **Attributes:**

    - `w`: the unknowns (q_dot(0), multipliers, t_f), float64 `(N,)`.
    - `t_f`: the final time.
    - `cost`: the performance measure of its motion.
    - `q_f`: the configuration at t_f, `(n,)`.
    - `residual`: ||F(w)||_2 from a fresh evaluation.
    - `count`: how many anchors' curves reached it.
    - `kind`: "minimum", "saddle", "maximum" or "degenerate" (second-order check of the cost
        on the constraint set), or "unchecked".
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
        return {
            "tf": self.t_f,
            "cost": self.cost,
            "qf": [float(x) for x in self.q_f],
            "w": [float(x) for x in self.w],
            "count": self.count,
            "residual": self.residual,
            "kind": self.kind,
            "related": [{"index": int(i), "relation": r} for i, r in self.related],
        }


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


def relate(solutions: list[Solution], angular: np.ndarray, rtol: float = 1e-7) -> None:
    """Fills `Solution.related` in place.

    Two solutions are "winding" relatives when they share t_f and their final configurations
    differ only by multiples of 2 pi in the angular coordinates (`angular`, a boolean mask
    over q), and "mirror" twins when they share t_f and cost but are otherwise different
    motions (for the paper's arm with L1 = L2, exchanging theta1 and theta2).
    """
    for sol in solutions:
        sol.related = []
    for i, a in enumerate(solutions):
        for j, b in enumerate(solutions):
            if i == j or not math.isclose(a.t_f, b.t_f, rel_tol=rtol, abs_tol=rtol):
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
            elif math.isclose(a.cost, b.cost, rel_tol=rtol, abs_tol=rtol):
                a.related.append((j, "mirror"))


def angular_mask(problem) -> np.ndarray:
    """Which configuration coordinates are angles (their names start with "theta")."""
    robot = getattr(problem, "robot", None)
    names = getattr(robot, "coordinate_names", ())
    return np.asarray([str(name).startswith("theta") for name in names], bool)


def to_json(payload: Any) -> str:
    """JSON with NumPy scalars and arrays converted."""

    def default(x):
        if isinstance(x, np.integer):
            return int(x)
        if isinstance(x, np.floating):
            return float(x)
        if isinstance(x, np.ndarray):
            return x.tolist()
        raise TypeError(f"not JSON serialisable: {type(x)}")

    return json.dumps(payload, indent=2, default=default)
