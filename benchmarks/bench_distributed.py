"""A sweep on executors: throughput against workers, and what one unit costs.

    python benchmarks/bench_distributed.py [--quick] [--values 8] [--anchors 1024]

- Throughput: `dh.sweep` of Example 1 over `--values` betas, `--anchors` anchors each, in
  this process (the local sweep) and on 1 and 2 workers of `dh.ProcessPool` and of a Dask
  `LocalCluster` (one thread per worker), `--unit` anchors per unit. Each engine runs the
  sweep once to warm its workers (they compile, or load from the compile cache), then once
  timed; the timed table is checked equal to the local one.
- Overhead per unit: one warm pool worker tracks the same `--anchors` anchors of one beta in
  units of 16 ... 512 (the private `track_jobs`, which records each unit's tracking time in
  the worker). Wall time per unit against unit size is fitted as `a + c * size`: `a` is the
  overhead per unit (sending, pickling, scheduling, and the tracker's fixed cost per call),
  `c` the cost per anchor; `a / (a + c * size)` is under 5% from `size = 19 a / c`. The
  part of `a` outside the tracker (wall minus the workers' tracking time, per unit) is
  reported apart, for the pool and for Dask.

The machine is shared: the load average before and after is recorded. Writes
results/distributed.json (results/distributed_quick.json with --quick) and prints tables.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import numpy as np

import dockhomotopy as dh

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, write_json  # noqa: E402

UNIT_SIZES = (16, 64, 256, 1024)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _sweep(betas, anchors, executor=None, unit=256):
    return dh.sweep(
        dh.example1(betas[0])[0],
        dh.example1_args,
        betas,
        parameter="beta_deg",
        num_anchors=anchors,
        progress=False,
        classify=False,
        executor=executor,
        unit_size=unit,
    )


def _agreement(table, local) -> dict:
    # Bitwise the same table, else how far apart: the same outcome counts per value, and
    # the largest relative difference of the rows' numbers (t_f, cost, q_f; not the
    # residual) over rows of the same rank.
    same_counts = [a["results"] for a in table.summaries] == [b["results"] for b in local.summaries]
    diffs = [
        abs(a[k] - b[k]) / max(abs(b[k]), 1e-300)
        for a, b in zip(table.rows, local.rows)
        if (a["beta_deg"], a["rank"]) == (b["beta_deg"], b["rank"])
        for k in a
        if k != "residual" and isinstance(a[k], float) and isinstance(b.get(k), float)
    ]
    return {
        "same_table": table.csv_text() == local.csv_text(),
        "same_counts": same_counts,
        "same_rows": len(table.rows) == len(local.rows),
        "max_rel_diff": max(diffs, default=0.0),
    }


def _throughput(name, workers, betas, anchors, unit, executor, local) -> dict:
    t0 = time.perf_counter()
    _sweep(betas, anchors, executor, unit)
    warm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = _sweep(betas, anchors, executor, unit)
    run_s = time.perf_counter() - t0
    paths = len(betas) * anchors
    return {
        "engine": name,
        "workers": workers,
        "first_sweep_s": warm_s,
        "run_s": run_s,
        "paths_per_s": paths / run_s,
        **_agreement(out, local),
    }


def _overhead(engine, executor, anchors, sizes) -> list[dict]:
    from dockhomotopy._distributed import Program, track_jobs
    from dockhomotopy._solve import _setup

    problem, args = dh.example1(45.0)
    _, plan, solver, per_call, scaled = _setup(
        problem, args, anchors, jax.random.PRNGKey(1), None, None, None, None, "auto", "auto", None
    )
    program = Program(problem, "auto", "auto", None, solver, per_call, 64)
    rows = []
    for size in sizes:
        jobs = [(0, args, scaled)]
        list(track_jobs(executor, program, jobs, size))  # warm: this shape compiles
        log = []
        t0 = time.perf_counter()
        list(track_jobs(executor, program, jobs, size, log=log))
        wall = time.perf_counter() - t0
        units = len(log)
        tracking = sum(entry[4] for entry in log)
        rows.append(
            {
                "engine": engine,
                "unit_size": size,
                "units": units,
                "wall_s": wall,
                "wall_per_unit_ms": wall / units * 1e3,
                "tracking_per_unit_ms": tracking / units * 1e3,
                "outside_tracker_per_unit_ms": (wall - tracking) / units * 1e3,
            }
        )
        _log(str(rows[-1]))
    return rows


def _fit(rows) -> dict:
    sizes = np.array([r["unit_size"] for r in rows], float)
    per_unit = np.array([r["wall_per_unit_ms"] for r in rows])
    c, a = np.polyfit(sizes, per_unit, 1)
    a, c = float(max(a, 0.0)), float(c)
    for r in rows:
        r["overhead_fraction"] = a / r["wall_per_unit_ms"]
    return {
        "overhead_per_unit_ms": a,
        "ms_per_anchor": c,
        "unit_size_for_5_percent": 19 * a / c if c > 0 else None,
        "outside_tracker_per_unit_ms": float(
            np.mean([r["outside_tracker_per_unit_ms"] for r in rows])
        ),
    }


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument("--values", type=int, default=8, help="betas in the sweep")
    parser.add_argument("--anchors", type=int, default=1024, help="anchors per beta")
    parser.add_argument("--unit", type=int, default=512, help="anchors per unit")
    parser.add_argument(
        "--overhead-anchors", type=int, default=2048, help="anchors of the overhead runs"
    )
    parser.add_argument("--no-dask", action="store_true", help="the process pool only")
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)
    values, anchors, unit = opts.values, opts.anchors, opts.unit
    sizes, overhead_anchors = UNIT_SIZES, opts.overhead_anchors
    if opts.quick:
        values, anchors, unit, sizes, overhead_anchors = 2, 32, 16, (16, 32), 32
    betas = [float(b) for b in np.linspace(-135.0, 45.0, values)]
    load_before = os.getloadavg()
    t_start = time.perf_counter()

    _log("local sweep ...")
    t0 = time.perf_counter()
    local = _sweep(betas, anchors)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    local = _sweep(betas, anchors)
    run = time.perf_counter() - t0
    paths = values * anchors
    throughput = [
        {
            "engine": "local",
            "workers": 0,
            "first_sweep_s": first,
            "run_s": run,
            "paths_per_s": paths / run,
            **_agreement(local, local),
        }
    ]
    _log(str(throughput[-1]))

    overhead = []
    for workers in (1, 2):
        _log(f"ProcessPool({workers}) ...")
        with dh.ProcessPool(workers) as pool:
            row = _throughput("pool", workers, betas, anchors, unit, pool, local)
            throughput.append(row)
            _log(str(row))
            if workers == 1:
                overhead += _overhead("pool", pool, overhead_anchors, sizes)
    if not opts.no_dask:
        from distributed import Client, LocalCluster

        for workers in (1, 2):
            _log(f"Dask LocalCluster({workers}) ...")
            with (
                LocalCluster(
                    n_workers=workers, threads_per_worker=1, dashboard_address=None
                ) as cluster,
                Client(cluster) as client,
            ):
                row = _throughput("dask", workers, betas, anchors, unit, client, local)
                throughput.append(row)
                _log(str(row))
                if workers == 1:
                    overhead += _overhead("dask", client.get_executor(), overhead_anchors, sizes)
    for r in throughput:
        r["speedup_vs_local"] = throughput[0]["run_s"] / r["run_s"]
    fits = {}
    for engine in ("pool", "dask"):
        rows = [r for r in overhead if r["engine"] == engine]
        if rows:
            fits[engine] = _fit(rows)

    payload = {
        "benchmark": "distributed",
        "quick": opts.quick,
        "problem": "Example 1 sweep over beta",
        "betas": betas,
        "anchors_per_value": anchors,
        "unit_size": unit,
        "overhead_anchors": overhead_anchors,
        "throughput": throughput,
        "overhead": {"rows": overhead, "fits": fits},
        "wall_s": time.perf_counter() - t_start,
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
    }
    path = write_json("distributed_quick" if opts.quick else "distributed", payload)
    print(f"\n### Throughput: {values} betas x {anchors} anchors, units of {unit}\n")
    cols = ["engine", "workers", "first_sweep_s", "run_s", "paths_per_s", "speedup_vs_local"]
    print(table(throughput, cols + ["same_table", "same_counts", "max_rel_diff"]))
    print(f"\n### One worker, {overhead_anchors} anchors of one beta in units of each size\n")
    cols = [
        "engine",
        "unit_size",
        "units",
        "wall_per_unit_ms",
        "tracking_per_unit_ms",
        "outside_tracker_per_unit_ms",
        "overhead_fraction",
    ]
    print(table(overhead, cols))
    for engine, fit in fits.items():
        if fit["unit_size_for_5_percent"] is None:
            print(f"\n{engine}: no fit (the cost per anchor came out <= 0: too few sizes)")
            continue
        print(
            f"\n{engine}: overhead {fit['overhead_per_unit_ms']:.3g} ms per unit "
            f"({fit['outside_tracker_per_unit_ms']:.3g} ms outside the tracker), "
            f"{fit['ms_per_anchor']:.3g} ms per anchor; under 5% from "
            f"{fit['unit_size_for_5_percent']:.0f} anchors per unit"
        )
    print(f"\nload average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
