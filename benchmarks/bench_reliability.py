"""Reliability of `track_batch` at scale (issue 13): paths per result code, false successes
(a success whose end point fails the NumPy residual of `_numpy_residual.py`, or the fault
map's NumPy twin), peak RSS and time, for Example 1 (>= 10^6 paths), Example 3 and Brown
n = 10 (10^5 each), and maps with faults (NaN regions, overflow, jumps, curves to infinity).

Each section runs in a process of its own (so that its peak RSS is its own); the JSON is
rewritten, atomically, after each section. Writes results/reliability.json
(reliability_quick.json with --quick).

    python benchmarks/bench_reliability.py [--quick] [--scale S] [--results-dir DIR]

`--scale` multiplies every count (e.g. 0.25 for a reduced full run); `--counts
example3=10000` sets one section's. A section is tracked `--part` paths at a time (2^16;
part i draws its anchors from `fold_in(PRNGKey(0), i)`), keeping only the counts of each
part, so that its peak memory is bounded whatever its count. `seconds` includes
compilation (a few seconds per section; most of --quick's time).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

# `python benchmarks/bench_reliability.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SEED = 0
FULL = {
    "example1": 2**20,
    "example3": 100_000,
    "brown10": 100_000,
    "nan_region": 16_384,
    "overflow": 16_384,
    "jump": 16_384,
    "to_infinity": 16_384,
}
QUICK = {
    "example1": 2048,
    "example3": 256,
    "brown10": 512,
    "nan_region": 256,
    "overflow": 256,
    "jump": 256,
    "to_infinity": 256,
}
RESIDUAL_TOL = 1e-10


# -- the fault maps, in JAX and in NumPy ------------------------------------------------
# n = 2, anchors U[-2, 2]^2.


def _fault_maps():
    import jax.numpy as jnp
    import numpy as np

    def nan_region(w, xp):
        # NaN wherever w0 > 1.5, else a cubic with the root (0.5^(1/3), 0.5^(1/3)).
        return xp.where(w[0] > 1.5, xp.nan, w**3 - 0.5)

    def overflow(w, xp):
        # exp(400 w) overflows to inf for w > 1.78; the root is log(2) / 400.
        return xp.exp(400.0 * w) - 2.0

    def jump(w, xp):
        # Jumps by 1 across w0 = 0.3; the one root is (2, 2) ((1, 1) lies past the jump).
        return w - xp.where(w[0] > 0.3, 2.0, 1.0)

    def to_infinity(w, xp):
        # No real root: the curves run off to infinity (w -> -inf).
        return xp.exp(w) + 1.0

    maps = dict(nan_region=nan_region, overflow=overflow, jump=jump, to_infinity=to_infinity)
    return {
        name: (lambda w, args, f=f: f(w, jnp), lambda w, f=f: f(w, np)) for name, f in maps.items()
    }


def _peak_rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


# Paths per call: a section is tracked in parts of this many and only their counts are kept,
# so that its peak memory does not grow with the number of paths it runs.
PART = 2**16


def _part(name: str, count: int, key):
    """`count` paths of section `name` from anchors drawn with `key`: the NumPy residual
    of every success, the codes, and how the section's paths were drawn."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    import dockhomotopy as dh
    from benchmarks import _numpy_residual as nr

    if name in ("example1", "example3"):
        problem, args = dh.example1() if name == "example1" else dh.example3()
        a = nr.numpy_args(args)
        numpy_f = nr.problem1_residual if name == "example1" else nr.problem2_residual
        report = dh.solve(problem, args, num_anchors=count, key=key, classify=False)
        r = report.track
        box = "solve's default (scaled bounded homotopy for Example 3)"
        homotopy = report.homotopy

        def numpy_residual(w):
            return np.linalg.norm(numpy_f(w, a))
    elif name == "brown10":

        def brown(w, args=None):
            return jnp.concatenate([(jnp.prod(w) - 1.0)[None], w[1:] + jnp.sum(w) - (w.size + 1)])

        anchors = jax.random.uniform(key, (count, 10), jnp.float64, -0.5, 0.5)
        r = dh.track_batch(brown, anchors)
        box, homotopy = "U[-0.5, 0.5]^10", "fixed-point"

        def numpy_residual(w):
            f = np.concatenate([[np.prod(w) - 1.0], w[1:] + np.sum(w) - (w.size + 1)])
            return np.linalg.norm(f)
    else:
        fn, numpy_f = _fault_maps()[name]
        anchors = jax.random.uniform(key, (count, 2), jnp.float64, -2.0, 2.0)
        r = dh.track_batch(fn, anchors)
        box, homotopy = "U[-2, 2]^2", "fixed-point"

        def numpy_residual(w):
            with np.errstate(all="ignore"):
                return np.linalg.norm(numpy_f(w))

    names = np.asarray(r.result_names())
    values = np.asarray(r.value)
    residuals = np.array([numpy_residual(values[i]) for i in np.flatnonzero(names == "successful")])
    return names, residuals, box, homotopy


def run_section(name: str, count: int, part: int = PART) -> dict:
    """One section, in this process: `count` paths of problem `name`, tracked `part` at a
    time (part i from the anchors of `fold_in(PRNGKey(SEED), i)`)."""
    import collections

    import jax
    import numpy as np

    base_rss = _peak_rss_mb()
    key = jax.random.PRNGKey(SEED)
    started = time.perf_counter()
    codes = collections.Counter()
    false, largest = 0, None
    for i, first in enumerate(range(0, count, part)):
        names, residuals, box, homotopy = _part(
            name, min(part, count - first), jax.random.fold_in(key, i)
        )
        codes.update(str(n) for n in names)
        false += int(np.sum(~(residuals <= RESIDUAL_TOL)))
        if residuals.size:
            largest = max(largest or 0.0, float(residuals.max()))
    seconds = time.perf_counter() - started
    peak = _peak_rss_mb()
    return {
        "section": name,
        "paths": count,
        "part": part,
        "anchor_box": box,
        "homotopy": homotopy,
        "codes": dict(sorted(codes.items())),
        "false_successes": false,
        "max_numpy_residual": largest,
        "seconds": seconds,
        "ms_per_path": seconds / count * 1e3,
        "peak_rss_mb": peak,
        "rss_at_start_mb": base_rss,
        "peak_rss_per_lane_kb": (peak - base_rss) * 1024 / count,
    }


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="small counts (a minute)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every count")
    parser.add_argument("--results-dir", default=None, help="where to write the JSON")
    parser.add_argument("--only", nargs="*", default=None, help="run these sections only")
    parser.add_argument(
        "--counts", nargs="*", default=(), help="SECTION=N: another count for a section"
    )
    parser.add_argument(
        "--part", type=int, default=PART, help=f"paths tracked per call (default {PART})"
    )
    parser.add_argument("--section", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--count", type=int, default=None, help=argparse.SUPPRESS)
    opts = parser.parse_args(argv)
    if opts.section is not None:
        print(json.dumps(run_section(opts.section, opts.count, opts.part)), flush=True)
        return None

    from benchmarks import _common
    from dockhomotopy import __version__
    from dockhomotopy._files import check_writable, json_text, write_text

    if opts.results_dir:
        _common.RESULTS_DIR = Path(opts.results_dir)
    name = "reliability_quick" if opts.quick else "reliability"
    path = check_writable(_common.RESULTS_DIR / f"{name}.json", "--results-dir")
    counts = {k: max(1, int(v * opts.scale)) for k, v in (QUICK if opts.quick else FULL).items()}
    for item in opts.counts:
        section, _, value = item.partition("=")
        if section not in counts or not value.isdigit() or int(value) < 1:
            parser.error(f"--counts takes SECTION=N with SECTION one of {list(counts)}")
        counts[section] = int(value)
    if opts.only:
        counts = {k: v for k, v in counts.items() if k in opts.only}
    payload = {
        "metadata": {
            "version": __version__,
            "command": " ".join(["python", *sys.argv]),
            "seed": SEED,
            "residual_tol": RESIDUAL_TOL,
            "scale": opts.scale,
            "quick": opts.quick,
            "part": opts.part,
        },
        "machine": _common.machine(),
        "sections": [],
    }
    for section, count in counts.items():
        out = subprocess.run(
            [sys.executable, __file__, "--section", section, "--count", str(count)]
            + ["--part", str(opts.part)],
            capture_output=True,
            text=True,
            check=False,
        )
        if out.returncode != 0:
            row = {"section": section, "paths": count, "error": out.stderr.strip()[-2000:]}
        else:
            row = json.loads(out.stdout.strip().splitlines()[-1])
        payload["sections"].append(row)
        write_text(path, json_text(payload))
        print(json.dumps(row), flush=True)
    rows = [
        {
            "section": r["section"],
            "paths": r["paths"],
            "codes": ", ".join(f"{k} {v}" for k, v in r.get("codes", {}).items()),
            "false successes": r.get("false_successes"),
            "max NumPy ||F||": r.get("max_numpy_residual"),
            "peak RSS MB": r.get("peak_rss_mb"),
            "s": r.get("seconds"),
        }
        for r in payload["sections"]
    ]
    print(_common.table(rows, list(rows[0])))
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
