"""Does a second process with the same shapes skip compilation? JAX's persistent
compilation cache, measured.

    python benchmarks/bench_compile.py [--quick] [--anchors 1024]

Runs the same child process twice with `JAX_COMPILATION_CACHE_DIR` set to a fresh temporary
directory and `jax_persistent_cache_min_compile_time_secs = 0`. The child times the first
(cold) call of `dh.track_batch` on Example 1 from N anchors, then a warm call. The first
process compiles and fills the cache; the second should find its programs there, so its first
call costs tracing plus a cache read rather than an XLA compile. Writes results/compile.json
(results/compile_quick.json with --quick).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

# `python benchmarks/bench_compile.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, write_json  # noqa: E402

CHILD = r"""
import json, sys, time
import jax
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
import dockhomotopy as dh

num = int(sys.argv[1])
problem, args = dh.example1(beta_deg=45.0)
lo, hi = problem.default_anchor_box()
key = jax.random.PRNGKey(0)
anchors = jax.random.uniform(key, (num, problem.num_unknowns), minval=lo, maxval=hi)
jax.block_until_ready(anchors)
t0 = time.perf_counter()
r = jax.block_until_ready(dh.track_batch(problem.residual, anchors, args))
first = time.perf_counter() - t0
t0 = time.perf_counter()
r = jax.block_until_ready(dh.track_batch(problem.residual, anchors, args))
warm = time.perf_counter() - t0
print("RESULT " + json.dumps({"first_s": first, "warm_s": warm,
                              "success": float(r.succeeded.mean())}))
"""


def _child(num: int, cache_dir: str) -> dict:
    env = dict(os.environ)
    env["JAX_COMPILATION_CACHE_DIR"] = cache_dir
    done = subprocess.run(
        [sys.executable, "-c", CHILD, str(num)],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"child process failed:\n{done.stderr[-4000:]}")
    line = [s for s in done.stdout.splitlines() if s.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT ") :])


def _size(path: Path) -> tuple[int, int]:
    files = [p for p in path.rglob("*") if p.is_file()]
    return len(files), sum(p.stat().st_size for p in files)


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--quick", action="store_true", help="8 anchors")
    parser.add_argument("--anchors", type=int, default=1024)
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)
    num = 8 if opts.quick else opts.anchors

    rows = []
    with tempfile.TemporaryDirectory(prefix="dockhomotopy-jax-cache-") as cache:
        for label in ("first process (empty cache)", "second process (cache filled)"):
            print(f"{label} ...", file=sys.stderr, flush=True)
            out = _child(num, cache)
            files, size = _size(Path(cache))
            rows.append(
                {
                    "process": label,
                    "anchors": num,
                    "first_call_s": out["first_s"],
                    "warm_call_s": out["warm_s"],
                    "compile_s": max(out["first_s"] - out["warm_s"], 0.0),
                    "success": out["success"],
                    "cache_files": files,
                    "cache_mb": size / 2**20,
                }
            )
    saved = rows[0]["first_call_s"] - rows[1]["first_call_s"]
    payload = {
        "benchmark": "compile",
        "quick": opts.quick,
        "problem": "Example 1, beta = 45 deg, dh.track_batch",
        "rows": rows,
        "first_call_saved_s": saved,
        "target": "Example 1 batch solver compiles in under 20 s; a second process does not "
        "pay it again",
    }
    path = write_json("compile_quick" if opts.quick else "compile", payload)
    print(
        table(
            rows,
            [
                "process",
                "anchors",
                "first_call_s",
                "warm_call_s",
                "compile_s",
                "cache_files",
                "cache_mb",
            ],
        )
    )
    print(f"\nsecond process's first call is {saved:.3g} s faster")
    print(f"wrote {path}")
    return payload


if __name__ == "__main__":
    main()
