"""Soft docking with accelerations (issue 16, item 1): φ = q̇ᵀq̇ + c q̈ᵀq̈ on the paper's arm
and targets, solved by `dh.solve`, checked by direct collocation, and followed to c → 0.

1. `dh.solve` of `soft_docking_example(c=1, problem=2, example=2)` (pose and velocity of
   the target (10t, 10 + 10t, t): six conditions) and of its Problem 1 (pose only), from
   the problem's defaults (fixed-point map, scaled, default anchor box): the anchors, how
   many reached a verified root, the outcome codes, the cheapest roots and their
   second-order class.
2. Direct collocation (`_collocation.py`, CasADi + IPOPT, Hermite–Simpson) of the same
   problems on meshes of N = 25, 50, 100, 200 intervals, started from the package's
   cheapest root and, for Problem 1 of Example 1, from a straight line: t_f and cost on
   each mesh, the observed order, and the relative difference with the package's root.
3. Continuation in c for Problem 1 of Example 1, tracked with `dh.track` on a
   `CustomHomotopy` (c = c_start^(1−α) c_end^α), from c = 1 in legs down to c = 0.003;
   the cost at each c against the first-order (straight-line) optimum of `dh.example1`,
   and a fit cost(c) ≈ L₀ + a√c + b c.
4. φ = q̈ᵀq̈ alone (`AccelerationNorm`), Problem 2 at fixed t_f by collocation: the cost
   falls like 1/t_f, so with a free t_f the infimum is 0 and not attained.

Writes `results/soft_docking.json` and prints tables.

    python benchmarks/bench_soft_docking.py [--anchors 1024] [--seed 0] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._collocation import collocate  # noqa: E402

MESHES = [25, 50, 100, 200]
QUICK_MESHES = [25, 50]
LEGS = [1.0, 0.3, 0.1, 0.03, 0.01, 0.003]
QUICK_LEGS = [1.0, 0.3, 0.1]


def _roots(report, count=5):
    return [
        {"t_f": s.t_f, "cost": s.cost, "kind": s.kind, "count": s.count, "residual": s.residual}
        for s in report.solutions[:count]
    ]


def _solve_row(dh, name, problem, args, anchors, key):
    t0 = time.perf_counter()
    report = dh.solve(problem, args, num_anchors=anchors, key=key)
    seconds = time.perf_counter() - t0
    return report, {
        "case": name,
        "anchors": report.anchors,
        "reached": report.reached,
        "rate": report.reached / report.anchors,
        "distinct": len(report.solutions),
        "results": {k: v for k, v in report.results.items() if v},
        "best_t_f": report.best.t_f if report.best else None,
        "best_cost": report.best.cost if report.best else None,
        "best_kind": report.best.kind if report.best else None,
        "cheapest": _roots(report),
        "seconds_with_compile": seconds,
    }


def _guess(np, problem, args, w):
    traj = problem.states(w, args, np.linspace(0.0, 1.0, 401) * float(w[-1]))
    return (
        np.linspace(0.0, 1.0, 401) * float(w[-1]),
        np.asarray(traj.q),
        np.asarray(traj.qdot),
        np.asarray(traj.qddot),
        float(w[-1]),
    )


def _collocation_rows(np, name, problem, args, w, meshes, c, guess=None):
    rows = []
    guess = _guess(np, problem, args, w) if guess is None else guess
    cost_root = float(problem.cost(w, args))
    for intervals in meshes:
        t0 = time.perf_counter()
        out = collocate(
            args,
            kind=problem.kind,
            match=problem.match,
            match_velocity=problem.match_velocity,
            c1=1.0,
            c2=c,
            intervals=intervals,
            guess=None if guess == "line" else guess,
        )
        rows.append(
            {
                "case": name,
                "start": "straight line" if guess == "line" else "package root",
                "intervals": intervals,
                "status": out["status"],
                "t_f": out["t_f"],
                "cost": out["cost"],
                "rel_diff_t_f": abs(out["t_f"] - float(w[-1])) / float(w[-1]),
                "rel_diff_cost": abs(out["cost"] - cost_root) / cost_root,
                "seconds": time.perf_counter() - t0,
            }
        )
    for prev, row, nxt in zip(rows, rows[1:], rows[2:]):
        ratio = abs(row["cost"] - prev["cost"]) / max(abs(nxt["cost"] - row["cost"]), 1e-300)
        nxt["observed_order"] = float(np.log2(ratio))
    return rows


def _continuation(dh, jax, jnp, np, eqx, legs):
    # Problem 1 of Example 1 at c = legs[0], then a tracked natural-parameter homotopy in c
    # for each leg, from the last leg's root; the scaling is that of c = legs[0] throughout.
    problem, args = dh.soft_docking_example(legs[0], 1, 1)
    report = dh.solve(problem, args, num_anchors=64)
    w = jnp.asarray(report.best.w)
    scaling = problem.scaling(args)

    def with_c(c):
        return eqx.tree_at(lambda p: p.lagrangian.acceleration_weight, problem, c)

    rows = [{"c": legs[0], "t_f": report.best.t_f, "cost": report.best.cost, "result": "solve"}]

    def rho(alpha, w_scaled, args_and_logs):
        args_, (log_start, log_end) = args_and_logs
        c = jnp.exp((1 - alpha) * log_start + alpha * log_end)
        return scaling.scaled_residual(with_c(c), w_scaled, args_)

    for c_start, c_end in zip(legs, legs[1:]):
        # Each leg's c in `args`: one compiled tracker serves every leg.
        logs = (jnp.log(c_start), jnp.log(c_end))
        res = dh.track(None, scaling.to_scaled(w), (args, logs), homotopy=dh.CustomHomotopy(rho))
        w_new = scaling.from_scaled(res.value)
        end = with_c(c_end)
        residual = float(jnp.linalg.norm(end.residual(w_new, args)))
        ok = bool(res.succeeded) and residual < 1e-8
        rows.append(
            {
                "c": c_end,
                "t_f": float(w_new[-1]),
                "cost": float(end.cost(w_new, args)),
                "result": str(res.result) if not ok else "successful",
                "residual": residual,
                "steps": int(res.stats["num_steps"]),
            }
        )
        if not ok:
            break
        w = w_new
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=int, default=1024)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="64 anchors, 2 meshes, 2 legs")
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    import dockhomotopy as dh

    anchors = 64 if opts.quick else opts.anchors
    meshes = QUICK_MESHES if opts.quick else MESHES
    legs = QUICK_LEGS if opts.quick else LEGS
    key = jax.random.PRNGKey(opts.seed)
    load_before = os.getloadavg()

    solve_rows, reports = [], {}
    for name, kind, example in (("problem2-example2", 2, 2), ("problem1-example2", 1, 2)):
        problem, args = dh.soft_docking_example(1.0, kind, example)
        report, row = _solve_row(dh, name, problem, args, anchors, key)
        solve_rows.append(row)
        reports[name] = (problem, args, report)
    problem, args = dh.soft_docking_example(1.0, 1, 1)
    report, row = _solve_row(dh, "problem1-example1", problem, args, min(anchors, 256), key)
    solve_rows.append(row)
    reports["problem1-example1"] = (problem, args, report)

    colloc = []
    for name, (problem, args, report) in reports.items():
        if report.best is not None:
            w = jnp.asarray(report.best.w)
            colloc += _collocation_rows(np, name, problem, args, w, meshes, 1.0)
    problem, args, report = reports["problem1-example1"]
    if report.best is not None:
        w = jnp.asarray(report.best.w)
        colloc += _collocation_rows(np, "problem1-example1", problem, args, w, meshes, 1.0, "line")

    first_order = dh.solve(*dh.example1(), num_anchors=256)
    limit = first_order.best.cost
    continuation = _continuation(dh, jax, jnp, np, eqx, legs)
    for row in continuation:
        row["gap_to_first_order"] = row["cost"] - limit
    good = [r for r in continuation if r["result"] in ("solve", "successful")]
    fit = None
    if len(good) >= 3:
        # The gap's law: gap = a√c + b c with L₀ the first-order optimum (its residual says
        # how well √c describes it), and L₀ free from the three smallest c.
        c = np.array([r["c"] for r in good])
        cost = np.array([r["cost"] for r in good])
        basis = np.stack([np.sqrt(c), c], axis=1)
        coef, residual, *_ = np.linalg.lstsq(basis, cost - limit, rcond=None)
        free = np.linalg.solve(np.stack([np.ones(3), np.sqrt(c[-3:]), c[-3:]], axis=1), cost[-3:])
        fit = {
            "c_fitted": c.tolist(),
            "a_sqrt_c": float(coef[0]),
            "b_c": float(coef[1]),
            "rms_residual": float(np.sqrt(residual[0] / c.size)) if residual.size else 0.0,
            "L0_from_three_smallest_c": float(free[0]),
            "first_order_optimum": limit,
            "rel_diff_L0": abs(float(free[0]) - limit) / limit,
        }

    _, args2 = dh.soft_docking_example(1.0, 2, 2)
    pure = []
    for t_f in [2.0, 8.0] if opts.quick else [2.0, 4.0, 8.0, 16.0, 32.0]:
        out = collocate(
            args2,
            kind=2,
            match=(0, 1, 2),
            match_velocity=(0, 1, 2),
            c1=0.0,
            c2=1.0,
            intervals=50,
            fixed_t_f=t_f,
        )
        pure.append({"t_f": t_f, "cost": out["cost"], "cost_times_t_f": out["cost"] * t_f})

    payload = {
        "benchmark": "soft_docking",
        "quick": opts.quick,
        "problem": "soft_docking_example: phi = qdot'qdot + c qddot'qddot, c = 1 s^2, the "
        "paper's arm from rest at C0 = 0; Example 2's target (10t, 10 + 10t, t) with pose and "
        "velocity (Problem 2, 6 conditions) or pose (Problem 1); Example 1's target (beta = 45)",
        "seed": opts.seed,
        "anchors": anchors,
        "homotopy": "the problem's defaults: fixed-point map, scaled (SoftDockingProblem."
        "scaling), scaled_anchor_box",
        "solve": solve_rows,
        "collocation": colloc,
        "continuation": {"legs": continuation, "fit": fit, "first_order_optimum": limit},
        "acceleration_norm_fixed_t_f": pure,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
    }
    path = _common.write_json("soft_docking_quick" if opts.quick else "soft_docking", payload)
    print(
        _common.table(
            solve_rows,
            [
                "case",
                "anchors",
                "reached",
                "rate",
                "distinct",
                "best_t_f",
                "best_cost",
                "best_kind",
            ],
        )
    )
    print(
        _common.table(
            colloc,
            [
                "case",
                "start",
                "intervals",
                "t_f",
                "cost",
                "rel_diff_t_f",
                "rel_diff_cost",
                "observed_order",
            ],
        )
    )
    print(_common.table(continuation, ["c", "t_f", "cost", "gap_to_first_order", "result"]))
    print("fit:", fit)
    print(_common.table(pure, ["t_f", "cost", "cost_times_t_f"]))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
