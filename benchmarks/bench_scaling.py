"""Throughput of dockhomotopy against batch size and against problem size.

    python benchmarks/bench_scaling.py [--quick] [--anchors 256]

- Batch size: `track_batch` on Example 1 (β = 45°) from 1, 16, 128, 1024 and 8192 anchors;
  paths per second and verified solutions per second should grow with the batch up to the
  cores' capacity and not collapse at 8192 from straggling paths.
- Problem size: Problem 1 (pose match, φ = q̇ᵀq̇) for planar manipulators with 3, 6, 12 and
  24 links (n = k + 2 coordinates, k + 6 unknowns), link lengths 22/k each so the reach
  stays the paper's 22 m, same target as Example 1; the per-path cost and its growth
  exponent, fitted as cost ∝ size^p by least squares on log-log, against the number of
  unknowns and against n.

One core, pinned (`--no-pin`: not; see `_common.pin_to_one_cpu`). Compilation is timed
apart from running (each shape compiles once). Writes
results/scaling.json (results/scaling_quick.json with --quick) and prints Markdown tables.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import dockhomotopy as dh

# `python benchmarks/bench_scaling.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, timed, write_json  # noqa: E402
from benchmarks._measure import verify  # noqa: E402

BATCHES = (1, 16, 128, 1024, 8192)
LINKS = (3, 6, 12, 24)
REACH = 22.0


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def link_problem(num_links: int, beta_deg: float = 45.0):
    """Problem 1 for a `num_links`-link arm meeting Example 1's target."""
    robot = dh.PlanarManipulator(num_links)
    problem = dh.DockingProblem(robot, dh.LinearTarget(), kind=1)
    base = dh.example1_args(beta_deg)
    args = {
        "r0": base["r0"],
        "v": base["v"],
        # Explicit float64 and no weak types: the 3-link case then reuses Example 1's
        # compiled solver (same shapes, same dtypes).
        "link_lengths": jnp.full((num_links,), REACH / num_links, dtype=jnp.float64),
        "C0": jnp.zeros(num_links + 2, dtype=jnp.float64),
    }
    return problem, args


def _measure(problem, args, num: int, repeats: int, seed: int = 0) -> dict:
    lo, hi = problem.default_anchor_box()
    anchors = jax.random.uniform(
        jax.random.PRNGKey(seed), (num, problem.num_unknowns), minval=lo, maxval=hi
    )
    result, first, warm = timed(
        lambda: dh.track_batch(problem.residual, anchors, args), repeats=repeats
    )
    ok, _, _ = verify(problem, args, np.asarray(result.value))
    return {
        "anchors": num,
        "unknowns": problem.num_unknowns,
        "coordinates": problem.num_coordinates,
        "compile_s": max(first - warm, 0.0),
        "run_s": warm,
        "us_per_path": warm / num * 1e6,
        "paths_per_s": num / warm,
        "verified": float(ok.mean()),
        "verified_per_s": float(ok.sum()) / warm,
        "mean_jac": float(np.mean(np.asarray(result.stats["num_jac"]))),
        "max_jac": int(np.max(np.asarray(result.stats["num_jac"]))),
    }


def growth_exponent(sizes, costs) -> float | None:
    """p in cost ∝ size^p, a least-squares fit on log-log."""
    sizes, costs = np.asarray(sizes, float), np.asarray(costs, float)
    if sizes.size < 2:
        return None
    return float(np.polyfit(np.log(sizes), np.log(costs), 1)[0])


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument("--anchors", type=int, default=256, help="anchors per link count")
    parser.add_argument("--batches", default=None, help="comma-separated batch sizes")
    parser.add_argument("--links", default=None, help="comma-separated link counts")
    parser.add_argument("--repeats", type=int, default=1, help="warm calls (best is kept)")
    _common.add_output_options(parser, pin=True)
    opts = parser.parse_args(argv)
    pinned = _common.apply_output_options(opts, pin=True)
    batches = (1, 8) if opts.quick else BATCHES
    links = (3, 4) if opts.quick else LINKS
    if opts.batches:
        batches = tuple(int(b) for b in opts.batches.split(","))
    if opts.links:
        links = tuple(int(k) for k in opts.links.split(","))
    num = 8 if opts.quick else opts.anchors
    repeats = max(1, opts.repeats)
    t0 = time.perf_counter()

    problem, args = dh.example1(beta_deg=45.0)
    batch_rows = []
    for b in batches:
        _log(f"batch {b} ...")
        batch_rows.append(_measure(problem, args, b, repeats))
        _log(str(batch_rows[-1]))

    link_rows = []
    for k in links:
        _log(f"{k} links ...")
        p, a = link_problem(k)
        row = {"links": k, **_measure(p, a, num, repeats)}
        # Per-path cost per Jacobian evaluation separates "more steps" from "costlier steps".
        row["us_per_jac"] = row["us_per_path"] / max(row["mean_jac"], 1.0)
        link_rows.append(row)
        _log(str(link_rows[-1]))

    exponents = {
        "per_path_vs_unknowns": growth_exponent(
            [r["unknowns"] for r in link_rows], [r["us_per_path"] for r in link_rows]
        ),
        "per_path_vs_coordinates": growth_exponent(
            [r["coordinates"] for r in link_rows], [r["us_per_path"] for r in link_rows]
        ),
        "per_jacobian_vs_unknowns": growth_exponent(
            [r["unknowns"] for r in link_rows], [r["us_per_jac"] for r in link_rows]
        ),
    }
    payload = {
        "benchmark": "scaling",
        "quick": opts.quick,
        "batch": {"problem": "Example 1, beta = 45 deg", "rows": batch_rows},
        "links": {
            "problem": f"Problem 1, phi = qdot^T qdot, k links of length {REACH:g}/k, "
            "Example 1's target",
            "anchors": num,
            "rows": link_rows,
            "growth_exponents": exponents,
            "target": "per-path cost grows no faster than about n^3",
        },
        "wall_s": time.perf_counter() - t0,
        "one_core_pinned": pinned,
    }
    path = write_json("scaling_quick" if opts.quick else "scaling", payload)
    print("\n### Throughput against batch size (Example 1)\n")
    cols = [
        "anchors",
        "compile_s",
        "run_s",
        "us_per_path",
        "paths_per_s",
        "verified",
        "verified_per_s",
        "mean_jac",
        "max_jac",
    ]
    print(table(batch_rows, cols))
    print(f"\n### Per-path cost against problem size ({num} anchors each)\n")
    cols = [
        "links",
        "unknowns",
        "compile_s",
        "run_s",
        "us_per_path",
        "verified",
        "mean_jac",
        "us_per_jac",
    ]
    print(table(link_rows, cols))
    print(
        "\ngrowth exponents (cost ∝ size^p): "
        + ", ".join(
            f"{k} = {v:.2f}" if v is not None else f"{k} = n/a" for k, v in exponents.items()
        )
    )
    print(f"\nwrote {path}")
    return payload


if __name__ == "__main__":
    main()
