"""Throughput of `track_batch` on Brown's almost-linear function (n = 5 and 50) for 1, 64,
1024 and 8192 anchors, with compilation timed apart, on one CPU (pinned; `--no-pin` not).
Writes results/tracker.json (tracker_quick.json with --quick).

    python benchmarks/bench_tracker.py [--quick] [--no-pin]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import dockhomotopy as dh

# `python benchmarks/bench_tracker.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, timed, write_json  # noqa: E402


def brown(x, args=None):
    n = x.shape[0]
    first = jnp.prod(x) - 1.0
    return jnp.concatenate([first[None], x[1:] + jnp.sum(x) - (n + 1)])


# Anchor boxes: U[-1, 1]^5 for n = 5; for n = 50 the curves from U[-1, 1]^50 wander to
# ||w|| ~ 1e3 at alpha ~ 1e-3 (the 50-fold product in F1), so the box is U[-0.1, 0.1]^50.
BOX = {5: 1.0, 50: 0.1}


def run(sizes=(5, 50), batches=(1, 64, 1024, 8192)) -> list[dict]:
    solver = dh.NormalFlow(rtol=5e-5, atol=5e-5)
    rows = []
    for n in sizes:
        for num in batches:
            box = BOX.get(n, 1.0)
            key = jax.random.PRNGKey(num)
            anchors = jax.random.uniform(key, (num, n), minval=-box, maxval=box)
            result, first, warm = timed(lambda a=anchors: dh.track_batch(brown, a, solver=solver))
            ok = np.asarray(result.succeeded)
            rows.append(
                {
                    "n": n,
                    "box": box,
                    "anchors": num,
                    "compile_s": max(first - warm, 0.0),
                    "run_s": warm,
                    "us_per_path": warm / num * 1e6,
                    "paths_per_s": num / warm,
                    "success": float(ok.mean()),
                    "mean_jac": float(np.mean(np.asarray(result.stats["num_jac"]))),
                    "max_residual": float(np.max(np.asarray(result.residual)[ok]))
                    if ok.any()
                    else None,
                }
            )
            print(rows[-1], flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small batches only")
    _common.add_output_options(parser, pin=True)
    opts = parser.parse_args(argv)
    pinned = _common.apply_output_options(opts, pin=True)
    batches = (1, 64) if opts.quick else (1, 64, 1024, 8192)
    rows = run(batches=batches)
    payload = {
        "problem": "Brown almost-linear, anchors U[-box,box]^n",
        "one_core_pinned": pinned,
        "rows": rows,
    }
    path = write_json("tracker_quick" if opts.quick else "tracker", payload)
    cols = ["n", "box", "anchors", "compile_s", "run_s", "us_per_path", "success", "mean_jac"]
    print(table(rows, cols))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
