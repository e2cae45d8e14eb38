"""A free-floating base (issue 16, item 2): Example 1's target reached by the paper's arm on
a base with thrusters (Example 1: the base position is part of q and of the cost) and on a
free-floating base (`free_floating_example`: the centre of mass stays put, the base recoils).

For each β, `dh.solve` of both problems from the same number of anchors (the defaults of
`dh.solve`: Problem 1, the paper's map, unscaled, default box). Writes
`results/free_floating.json`: per β and robot the anchors, how many reached a verified root,
the outcome codes, the distinct roots and the cheapest, with its cost split into the base's
and the joints' parts (straight-line extremals: each part is |Δq|²/t_f); for the floating
base also how far the base moves, the centre of mass's largest drift and the largest
angular momentum the reaction wheels must take up.

    python benchmarks/bench_free_floating.py [--anchors 256] [--seed 0] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402

BETAS = [45.0, -135.0, 0.0, 90.0]
QUICK_BETAS = [45.0]


def _row(dh, jnp, np, name, problem, args, report, seconds):
    best = report.best
    row = {
        "robot": name,
        "anchors": report.anchors,
        "reached": report.reached,
        "distinct": len(report.solutions),
        "results": {k: v for k, v in report.results.items() if v},
        "seconds_with_compile": seconds,
        "cheapest_t_f": best.t_f if best else None,
        "cheapest_cost": best.cost if best else None,
        "cheapest_kind": best.kind if best else None,
        "cheapest_count": best.count if best else 0,
    }
    if best is None:
        return row
    traj = problem.trajectory(jnp.asarray(best.w), args, 201)
    q = np.asarray(traj.q)
    dq = q[-1] - q[0]
    joints = np.asarray(problem.robot.angles)
    row["cost_joints"] = float(np.sum(dq[joints] ** 2) / best.t_f)
    row["cost_base"] = float(np.sum(dq[~joints] ** 2) / best.t_f)
    robot = problem.robot
    if isinstance(robot, dh.FreeFloatingManipulator):
        qs, qdots = traj.q, traj.qdot
        base = np.asarray(robot.base_position(qs, args))
        com = np.asarray(robot.system_centre_of_mass(qs, args))
        h = np.asarray(jax_vmap(lambda a, b: robot.angular_momentum(a, b, args))(qs, qdots))
        row["base_moved_m"] = float(np.linalg.norm(base[-1] - base[0]))
        row["base_path_max_m"] = float(np.max(np.linalg.norm(base - base[0], axis=-1)))
        row["com_drift_max_m"] = float(np.max(np.linalg.norm(com - com[0], axis=-1)))
        row["wheel_momentum_max"] = float(np.max(np.abs(h)))
    else:
        row["base_moved_m"] = float(np.linalg.norm(dq[~joints]))
    return row


def jax_vmap(fn):
    import jax

    return jax.vmap(fn)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="8 anchors, β = 45° only")
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)

    import jax
    import jax.numpy as jnp
    import numpy as np

    import dockhomotopy as dh

    anchors = 8 if opts.quick else opts.anchors
    betas = QUICK_BETAS if opts.quick else BETAS
    key = jax.random.PRNGKey(opts.seed)
    load_before = os.getloadavg()
    rows = []
    for beta in betas:
        for name, make in (("example1", dh.example1), ("free-floating", dh.free_floating_example)):
            problem, args = make(beta)
            t0 = time.perf_counter()
            report = dh.solve(problem, args, num_anchors=anchors, key=key)
            seconds = time.perf_counter() - t0
            row = _row(dh, jnp, np, name, problem, args, report, seconds)
            rows.append({"beta_deg": beta, **row})

    payload = {
        "benchmark": "free_floating",
        "quick": opts.quick,
        "problem": "Example 1's target (10t, 10 + 10t, beta), Problem 1; example1 (base moved "
        "by thrusters, q = (x0, y0, theta1..3)) against free_floating_example (q = theta1..3, "
        "centre of mass fixed; masses base 2000 kg, links 200, 200, 40 kg)",
        "seed": opts.seed,
        "anchors": anchors,
        "homotopy": "fixed-point (the default for Problem 1), unscaled, default anchor box",
        "rows": rows,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
    }
    path = _common.write_json("free_floating_quick" if opts.quick else "free_floating", payload)
    columns = [
        "beta_deg",
        "robot",
        "reached",
        "distinct",
        "cheapest_t_f",
        "cheapest_cost",
        "cost_base",
        "cost_joints",
        "cheapest_count",
        "base_moved_m",
    ]
    print(_common.table(rows, columns))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
