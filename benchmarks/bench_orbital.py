"""The orbital target (issue 16, item 3): a sweep over the tumble rate ω with the
probability-one report at each value, and the same target integrated by diffrax.

`dh.sweep` of `orbital_example` (Clohessy–Wiltshire position in closed form, tumbling at ω)
over ω, one compiled solver for every value; then `orbital_ode_example` (the two-body
equations integrated by diffrax) at ω = 0.05 rad/s, whose cheapest root is compared with the
closed form's. Writes `results/orbital.json`: per ω the anchors, how many reached a verified
root, the outcome codes, the distinct roots and the cheapest; the timings and the load
average before and after (the machine is shared).

    python benchmarks/bench_orbital.py [--anchors 64] [--seed 0] [--quick]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

# `python benchmarks/bench_orbital.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402

OMEGAS = [-0.2, -0.1, -0.05, -0.02, 0.0, 0.02, 0.05, 0.1, 0.2]
QUICK_OMEGAS = [0.05, 0.1]


def _cheapest(report, count=4):
    return [
        {"t_f": s.t_f, "cost": s.cost, "kind": s.kind, "count": s.count, "residual": s.residual}
        for s in report.solutions[:count]
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="8 anchors, two values of ω")
    parser.add_argument("--no-ode", action="store_true", help="leave out the diffrax target")
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)

    import jax

    import dockhomotopy as dh

    anchors = 8 if opts.quick else opts.anchors
    omegas = QUICK_OMEGAS if opts.quick else OMEGAS
    key = jax.random.PRNGKey(opts.seed)
    load_before = os.getloadavg()

    problem, _ = dh.orbital_example()
    t0 = time.perf_counter()
    table = dh.sweep(
        problem,
        lambda omega: dh.orbital_args(omega),
        omegas,
        parameter="omega",
        num_anchors=anchors,
        key=key,
        progress=False,
    )
    sweep_seconds = time.perf_counter() - t0
    rows = []
    for summary, report in zip(table.summaries, table.reports):
        best = report.best
        rows.append(
            {
                "omega": summary["omega"],
                "anchors": report.anchors,
                "reached": report.reached,
                "distinct": len(report.solutions),
                "results": {k: v for k, v in report.results.items() if v},
                "cheapest_t_f": best.t_f if best else None,
                "cheapest_cost": best.cost if best else None,
                "cheapest_kind": best.kind if best else None,
                "cheapest_count": best.count if best else 0,
                "cheapest": _cheapest(report),
            }
        )

    ode = None
    if not opts.no_ode:
        closed = next(r for r in rows if r["omega"] == 0.05)
        problem_ode, args_ode = dh.orbital_ode_example(0.05)
        t0 = time.perf_counter()
        report = dh.solve(
            problem_ode, args_ode, num_anchors=anchors, key=jax.random.fold_in(key, 0)
        )
        seconds = time.perf_counter() - t0
        best = report.best
        ode = {
            "omega": 0.05,
            "anchors": report.anchors,
            "reached": report.reached,
            "distinct": len(report.solutions),
            "results": {k: v for k, v in report.results.items() if v},
            "cheapest": _cheapest(report),
            "seconds_with_compile": seconds,
            "t_f_minus_closed_form": (
                best.t_f - closed["cheapest_t_f"] if best and closed["cheapest_t_f"] else None
            ),
        }

    payload = {
        "machine": _common.machine(),
        "benchmark": "orbital",
        "quick": opts.quick,
        "problem": "orbital_example: CW target (400 km orbit), tumbling at omega, Problem 1",
        "seed": opts.seed,
        "anchors": anchors,
        "homotopy": "fixed-point (the default for Problem 1), unscaled, default anchor box",
        "sweep_seconds_with_compile": sweep_seconds,
        "rows": rows,
        "ode_target": ode,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
    }
    path = _common.write_json("orbital_quick" if opts.quick else "orbital", payload)
    columns = ["omega", "anchors", "reached", "distinct", "cheapest_t_f", "cheapest_cost"]
    print(_common.table(rows, columns))
    if ode:
        best = ode["cheapest"][0] if ode["cheapest"] else None
        print(
            f"ODE target (two-body, diffrax), omega = 0.05: {ode['reached']}/{ode['anchors']} "
            f"reached, cheapest t_f = {best['t_f'] if best else None} "
            f"(closed-form CW minus: {ode['t_f_minus_closed_form']})"
        )
    print(f"sweep {sweep_seconds:.1f} s with compile; load {load_before} -> {os.getloadavg()}")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
