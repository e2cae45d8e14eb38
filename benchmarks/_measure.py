"""What every method in the comparison is measured by: verification of its end points with a
fresh evaluation of the JAX residual, distinct solutions, the lowest cost, and rates."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import numpy as np

# A start counts only if its end point passes the checks `dh.solve` makes (a fresh residual of
# at most RESIDUAL_TOL, t_f > 0); end points within SAME_ROOT_RTOL are one solution.
from dockhomotopy._analysis import RESIDUAL_TOL, distinct_roots

# Costs within this relative distance of the lowest count as reaching the lowest-cost one.
SAME_COST_RTOL = 1e-8


@eqx.filter_jit
def _check(problem, ws, args):
    norms = jax.numpy.linalg.norm(jax.vmap(problem.residual, in_axes=(0, None))(ws, args), axis=1)
    costs = jax.vmap(problem.cost, in_axes=(0, None))(ws, args)
    return norms, costs


@dataclasses.dataclass
class Outcome:
    """The end points of one method from every start, and how long it took."""

    method: str
    ws: np.ndarray
    compile_s: float
    run_s: float
    note: str = ""


def verify(problem, args, ws: np.ndarray):
    """`(verified, norms, costs)` for end points `ws` (N, n): ‖F‖ ≤ 1e-10 on a fresh JAX
    evaluation, finite, and t_f > 0."""
    ws = np.asarray(ws, dtype=np.float64)
    norms, costs = _check(problem, jax.numpy.asarray(ws), args)
    norms, costs = np.asarray(norms), np.asarray(costs)
    finite = np.all(np.isfinite(ws), axis=1) & np.isfinite(norms) & np.isfinite(costs)
    verified = finite & (norms <= RESIDUAL_TOL) & (ws[:, -1] > 0)
    return verified, norms, costs


def summarise(problem, args, outcomes: list[Outcome]) -> list[dict]:
    """One row of measures per method. The lowest cost is the lowest any method verified."""
    checked = [(o, *verify(problem, args, o.ws)) for o in outcomes]
    all_costs = [c[v] for _, v, _, c in checked if v.any()]
    best = float(np.min(np.concatenate(all_costs))) if all_costs else np.nan
    rows = []
    for o, ok, norms, costs in checked:
        num = o.ws.shape[0]
        good = o.ws[ok]
        at_best = ok & np.isclose(costs, best, rtol=SAME_COST_RTOL, atol=0.0)
        rows.append(
            {
                "method": o.method,
                "starts": num,
                "compile_s": o.compile_s,
                "run_s": o.run_s,
                "ms_per_start": o.run_s / num * 1e3,
                "verified": float(ok.mean()),
                "distinct": len(distinct_roots(good)),
                "lowest_cost": float(costs[ok].min()) if ok.any() else None,
                "at_best": float(at_best.mean()),
                "verified_per_s": float(ok.sum()) / o.run_s if o.run_s > 0 else None,
                "median_residual": float(np.median(norms[np.isfinite(norms)]))
                if np.isfinite(norms).any()
                else None,
                "note": o.note,
            }
        )
    return rows


def ratio(rows: list[dict], numerator: str, denominator: str) -> float | None:
    """Verified solutions per second of one method over another's, where both exist."""
    by_name = {r["method"]: r for r in rows}
    num = by_name.get(numerator, {}).get("verified_per_s")
    den = by_name.get(denominator, {}).get("verified_per_s")
    if num is None or not den:
        return None
    return num / den


COLUMNS = [
    "method",
    "starts",
    "compile_s",
    "run_s",
    "ms_per_start",
    "verified",
    "distinct",
    "at_best",
    "verified_per_s",
    "note",
]
