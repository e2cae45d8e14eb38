"""The weighted problems (φ = q̇ᵀM(q)q̇, `weighted_example(kind)`) per path, kind 1 and kind 2
in one process (issue 11's "per path at most 10x kind 1 in the same run").

For each kind: `dh.solve(problem, args, num_anchors=N, key=PRNGKey(9), threads=1,
workers=0, classify=False)` once to compile (the same size), then the measured call with
`PRNGKey(0)`. Per path: seconds, Jacobians, the outcome codes, the verified answers (roots
and answers at a bound) and the cheapest root. With `--before`, the shooting tracks on its
accurate tolerances (`Shooting(tracking_tol=None)`), as before session 15, and with
`--tracking-tol X` at rtol = atol = X; with `--lanes vectorised`, the flow's lanes are
integrated side by side under `vmap`, as before session 16 (`Shooting.lanes`).

Writes `results/weighted.json` (`weighted_before.json` with `--before`, `_vectorised` or
`_sequential` appended with `--lanes`, `_tolX` with `--tracking-tol`) and prints a table.
`--once` skips the warm-up call (the time then includes compiling) and `--workers K` tracks
in K worker processes (with `--no-pin`): for the large batches of the verified fraction.

`--steps` splits the per-path cost into its three factors: Jacobians per path, integration
steps per Jacobian, and the time of one integration step of one Jacobian. After the measured
call, the same call again records every curve's accepted points (not timed), and the tracked
map's flow is integrated at each of them, counting its adaptive steps (the variational
equations take the flow's own steps, so this is the Jacobian's step count too). The mean
over a path's points, weighted by the path's Jacobians, is `integration_steps`; then
`us_per_step` = s_per_path / (jacobians_per_path × integration_steps). With both kinds,
the kind 2 / kind 1 ratio is printed as the product of the three ratios.

    python benchmarks/bench_weighted.py [--anchors 16] [--before] [--tracking-tol X]
        [--lanes auto] [--kinds 1,2] [--once] [--workers K] [--steps] [--quick] [--no-pin]

`--quick` (the test suite's) is `--anchors 4 --kinds 1`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402


def _row(dh, jax, np, kind: int, anchors: int, before: bool, lanes: str, opts) -> dict:
    import equinox as eqx

    problem, args = dh.weighted_example(kind)
    tol = dh.Shooting().tracking_tol if opts.tracking_tol is None else opts.tracking_tol
    shooting = dh.Shooting(tracking_tol=None if before else tol, lanes=lanes)
    problem = eqx.tree_at(lambda p: p.shooting, problem, shooting)
    threads = None if opts.workers else 1  # workers are for a call that names no threads
    options = dict(threads=threads, workers=opts.workers, classify=False)
    first = None
    if not opts.once:
        t0 = time.perf_counter()
        dh.solve(problem, args, num_anchors=anchors, key=jax.random.PRNGKey(9), **options)
        first = time.perf_counter() - t0
    t0 = time.perf_counter()
    r = dh.solve(problem, args, num_anchors=anchors, key=jax.random.PRNGKey(0), **options)
    seconds = time.perf_counter() - t0
    row = {
        "kind": kind,
        "anchors": anchors,
        "tracking_tol": None if before else problem.shooting.tracking_tol,
        "lanes": lanes,
        "workers": opts.workers,
        "once": opts.once,
        "sequential": problem.shooting.sequential(),
        "first_call_s": first,
        "s_per_path": seconds / anchors,
        "jacobians_per_path": float(np.mean(np.asarray(r.track.stats["num_jac"]))),
        "results": {k: v for k, v in r.results.items() if v},
        "verified_answers": r.reached + r.at_bound,
        "best_t_f": None if r.best is None else r.best.t_f,
        "best_cost": None if r.best is None else r.best.cost,
    }
    if opts.steps:
        record = dict(options, options={"record": 8192})
        recorded = dh.solve(problem, args, num_anchors=anchors, key=jax.random.PRNGKey(0), **record)
        steps = _integration_steps(jax, np, problem, args, recorded)
        jac = np.asarray(recorded.track.stats["num_jac"], dtype=float)
        row["integration_steps"] = float(np.sum(steps * jac) / np.sum(jac))
        row["us_per_step"] = 1e6 * seconds / np.sum(jac * steps)
    return row


def _integration_steps(jax, np, problem, args, report):
    # Per path: the mean number of adaptive steps the tracked map's flow takes at the
    # curve's recorded points (the unknowns w are the columns after alpha).
    import diffrax

    tracked = problem.for_tracking()
    shooting, equations = tracked.shooting, tracked.euler_lagrange
    c0 = tracked.initial_configuration(args)
    n, last = tracked.num_coordinates, tracked.num_unknowns - 1

    @jax.jit
    @jax.vmap
    def count(w):
        save = diffrax.SaveAt(t1=True)
        return shooting._solve(equations, c0, w[:n], w[last], args, save)[2]

    # Every path's recorded points in one batch (one compile, whatever the curves' lengths),
    # then each path's mean.
    curve = report.track.curve
    ys, counts = np.asarray(curve.y), np.asarray(curve.count)
    recorded = np.arange(ys.shape[1]) < counts[:, None]
    steps = np.asarray(count(ys[recorded][:, 1:]), dtype=float)
    path = np.repeat(np.arange(counts.size), counts)
    return np.bincount(path, weights=steps, minlength=counts.size) / counts


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--anchors", type=int, default=16)
    parser.add_argument("--kinds", default="1,2", help="which kinds, e.g. 1,2 or 1")
    parser.add_argument("--before", action="store_true", help="track on the accurate map")
    parser.add_argument(
        "--tracking-tol",
        type=float,
        default=None,
        help="the tracked map's tolerance (Shooting.tracking_tol; default: its default)",
    )
    parser.add_argument(
        "--lanes", default="auto", choices=("auto", "sequential", "vectorised"),
        help="Shooting(lanes=...): the flow's lanes one by one, or side by side under vmap",
    )  # fmt: skip
    parser.add_argument(
        "--once", action="store_true",
        help="no warm-up call: one call per kind, compile included (for large batches)",
    )  # fmt: skip
    parser.add_argument(
        "--workers", type=int, default=0,
        help="worker processes of the measured calls (0: this process; use with --no-pin)",
    )  # fmt: skip
    parser.add_argument(
        "--steps", action="store_true",
        help="also count the integration steps per Jacobian (a second, recording call)",
    )  # fmt: skip
    parser.add_argument("--quick", action="store_true", help="--anchors 4 --kinds 1")
    _common.add_output_options(parser, pin=True)
    opts = parser.parse_args(argv)
    if opts.quick:
        opts.anchors, opts.kinds = 4, "1"
    try:
        kinds = [int(k) for k in opts.kinds.split(",")]
    except ValueError:
        parser.error(f"--kinds must be a list of 1 and 2, got {opts.kinds!r}")
    if opts.workers < 0:
        parser.error("--workers must be >= 0")
    if opts.tracking_tol is not None and not 0 < opts.tracking_tol < 1:
        parser.error("--tracking-tol must be in (0, 1)")
    if opts.anchors < 1 or not set(kinds) <= {1, 2}:
        parser.error("--anchors must be >= 1 and --kinds a list of 1 and 2")
    pinned = _common.apply_output_options(opts, pin=True)

    import jax
    import numpy as np

    import dockhomotopy as dh

    rows = [_row(dh, jax, np, kind, opts.anchors, opts.before, opts.lanes, opts) for kind in kinds]
    ratio = None
    if len(rows) == 2:
        ratio = rows[1]["s_per_path"] / rows[0]["s_per_path"]
    name = "weighted_before" if opts.before else "weighted"
    name += "" if opts.lanes == "auto" else f"_{opts.lanes}"
    name += "" if opts.tracking_tol is None else f"_tol{opts.tracking_tol:g}"
    name += "_steps" if opts.steps else ""
    path = _common.write_json(name, {"pinned": pinned, "rows": rows, "kind2_over_kind1": ratio})
    print(_common.table(rows, ["kind", "anchors", "s_per_path", "jacobians_per_path",
                               "verified_answers", "best_cost"]))  # fmt: skip
    if ratio is not None:
        print(f"kind 2 / kind 1 per path: {ratio:.0f}x")
        if opts.steps:
            a, b = rows
            factors = [
                b[k] / a[k] for k in ("jacobians_per_path", "integration_steps", "us_per_step")
            ]
            print("  = Jacobians per path {:.2f}x * integration steps per Jacobian {:.2f}x * "
                  "time per step {:.2f}x".format(*factors))  # fmt: skip
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
