"""Time to answer: what a user waits for, in fresh processes, from the command to the result.

    python benchmarks/bench_time_to_answer.py [--anchors 1024,8192] [--examples 1,3]
                                              [--repeats 2] [--quick]

For each example and anchor count, each a fresh Python process timed from start to exit:

- `cli-empty-cache`: `python -m dockhomotopy solve --example E --anchors N --json` with an
  empty compile cache (`DOCKHOMOTOPY_CACHE_DIR` a new directory): start-up, compilation,
  tracking, verification, the JSON;
- `cli-warm-cache`: the same command again, the cache filled by the run before (best of
  `--repeats`);
- `script-warm-cache`: a script that imports dockhomotopy and calls `dh.solve(problem, args,
  num_anchors=N, key=PRNGKey(0))` once (the README's quick start), same cache;
- `scipy-multistart`: a script that imports NumPy and scipy (no JAX) and runs
  `scipy.optimize.root(method="hybr")` from the same anchors (`dh.solve_anchors`, key 0, the
  anchors the command tracks) on the closed-form NumPy residual
  (`benchmarks/_multistart.py`, `benchmarks/_numpy_residual.py`);

and once, as the floor no JAX program can go under, `python -c "import jax"` (and
`python -c "import dockhomotopy"`), best of `--repeats`.

The children run without any JAX_* or DOCKHOMOTOPY_* variable of this process (a cache of the
caller's would decide the timings) and unpinned, as a user runs them. "verified" is the
command's `reached` (the package's own fresh-residual check); scipy's end points are checked
the same way here (||F|| <= 1e-10 by the JAX residual, t_f > 0). The machine's load average
is recorded before each measurement. Writes results/time_to_answer.json
(time_to_answer_quick.json with --quick) and prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import jax
import numpy as np

import dockhomotopy as dh

ROOT = Path(__file__).resolve().parents[1]
# `python benchmarks/bench_time_to_answer.py` puts benchmarks/ on the path, not the root.
sys.path.insert(0, str(ROOT))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, write_json  # noqa: E402
from benchmarks._measure import verify  # noqa: E402
from benchmarks._numpy_residual import numpy_args  # noqa: E402

# The acceptance: seconds a warm-cache command may take over `import jax`, and an
# empty-cache one in all (Example 1, 1024 anchors).
WARM_OVER_IMPORT_S = 1.5
EMPTY_S = 8.0

SCRIPT = textwrap.dedent(
    """
    import sys
    import jax
    import dockhomotopy as dh
    example, num = int(sys.argv[1]), int(sys.argv[2])
    problem, args = {1: lambda: dh.example1(45.0), 3: dh.example3}[example]()
    report = dh.solve(problem, args, num_anchors=num, key=jax.random.PRNGKey(0))
    print(report.reached)
    """
)

SCIPY = textwrap.dedent(
    """
    import sys
    import numpy as np
    from benchmarks._multistart import root_all
    from benchmarks import _numpy_residual as nr
    data = np.load(sys.argv[1])
    anchors = data["anchors"]
    a = {k[2:]: data[k] for k in data.files if k.startswith("a_")}
    residual = {"1": nr.problem1_residual, "3": nr.problem2_residual}[sys.argv[2]]
    ws, failures = root_all(residual, a, anchors, "hybr")
    np.save(sys.argv[3], ws)
    """
)


# The command in-process, with JAX's own timers of every program it traces, lowers and
# compiles (`jax.monitoring` duration events; "compile" is a cache read when it hits).
PROGRAMS = textwrap.dedent(
    """
    import contextlib, io, json, sys
    from jax import monitoring
    from jax._src import dispatch
    import dockhomotopy.cli as cli
    stages = {
        dispatch.JAXPR_TRACE_EVENT: "trace_s",
        dispatch.JAXPR_TO_MLIR_MODULE_EVENT: "lower_s",
        dispatch.BACKEND_COMPILE_EVENT: "compile_s",
    }
    programs = {}

    def listen(event, seconds, **kwargs):
        if event in stages:
            name = str(kwargs.get("fun_name", "?"))
            if name.startswith("jit(") and name.endswith(")"):
                name = name[4:-1]  # lowering and compiling name the program of f "jit(f)"
            row = programs.setdefault(name, {"trace_s": 0.0, "lower_s": 0.0, "compile_s": 0.0})
            row[stages[event]] += seconds

    monitoring.register_event_duration_secs_listener(listen)
    with contextlib.redirect_stdout(io.StringIO()):
        rc = cli.main(["solve", "--example", sys.argv[1], "--anchors", sys.argv[2], "--json"])
    assert rc == 0
    print(json.dumps(programs))
    """
)


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _env(cache: Path | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "DOCKHOMOTOPY_"))}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")]))
    if cache is not None:
        env["DOCKHOMOTOPY_CACHE_DIR"] = str(cache)
    return env


def _timed(cmd: list[str], env: dict) -> tuple[float, str, float]:
    """`(wall seconds, stdout, load average before)` of one fresh process."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr[-3000:]}")
    return seconds, done.stdout, load


def _best(cmd, env, repeats):
    runs = [_timed(cmd, env) for _ in range(repeats)]
    best = min(runs, key=lambda r: r[0])
    return best, [r[0] for r in runs], [r[2] for r in runs]


def floors(repeats: int) -> dict:
    """Best wall time of `import jax` and of `import dockhomotopy` in fresh processes."""
    out = {}
    for name in ("jax", "dockhomotopy"):
        name, code = f"import_{name}", f"import {name}"
        (seconds, _, load), all_s, loads = _best([sys.executable, "-c", code], _env(), repeats)
        out[name] = {"seconds": seconds, "runs_s": all_s, "load": loads}
        _log(f"{name}: {seconds:.2f} s (load {load:.2f})")
    return out


def _problem(example: int):
    return dh.example1(45.0) if example == 1 else dh.example3()


def measure(example: int, num: int, repeats: int, work: Path) -> list[dict]:
    """The four rows of one example at `num` anchors."""
    cache = work / f"cache-example{example}-{num}"
    cli = [sys.executable, "-m", "dockhomotopy", "solve", "--example", str(example)]
    cli += ["--anchors", str(num), "--json"]
    rows = []

    def row(method, seconds, verified, runs_s, loads, note=""):
        rows.append(
            {
                "example": example,
                "anchors": num,
                "method": method,
                "wall_s": seconds,
                "verified": verified,
                "runs_s": runs_s,
                "load": loads,
                "note": note,
            }
        )
        _log(f"example {example}, {num} anchors, {method}: {seconds:.2f} s, {verified} verified")

    seconds, out, load = _timed(cli, _env(cache))
    files = sum(1 for p in cache.iterdir() if not p.name.startswith("."))
    row(
        "cli-empty-cache",
        seconds,
        json.loads(out)["reached"],
        [seconds],
        [load],
        f"{files} programs stored",
    )
    (seconds, out, _), runs, loads = _best(cli, _env(cache), repeats)
    row("cli-warm-cache", seconds, json.loads(out)["reached"], runs, loads)
    script = [sys.executable, "-c", SCRIPT, str(example), str(num)]
    (seconds, out, _), runs, loads = _best(script, _env(cache), 1)
    row("script-warm-cache", seconds, int(out.strip().splitlines()[-1]), runs, loads)

    problem, args = _problem(example)
    anchors = np.asarray(dh.solve_anchors(problem, args, num, jax.random.PRNGKey(0)))
    data = work / f"anchors-{example}-{num}.npz"
    np.savez(data, anchors=anchors, **{f"a_{k}": v for k, v in numpy_args(args).items()})
    ends = work / f"scipy-{example}-{num}.npy"
    scipy = [sys.executable, "-c", SCIPY, str(data), str(example), str(ends)]
    (seconds, _, _), runs, loads = _best(scipy, _env(), 1)
    ok, _, _ = verify(problem, args, np.load(ends))
    row("scipy-multistart", seconds, int(ok.sum()), runs, loads, "root(hybr), no JAX import")
    return rows


def programs(example: int, num: int, work: Path) -> dict:
    """Per program of the command: seconds tracing, lowering and compiling, with an empty
    cache and then with the cache it filled (`--programs`)."""
    cache = work / f"programs-{example}-{num}"
    cmd = [sys.executable, "-c", PROGRAMS, str(example), str(num)]
    out = {}
    for state in ("empty_cache", "warm_cache"):
        seconds, stdout, load = _timed(cmd, _env(cache))
        rows = json.loads(stdout.strip().splitlines()[-1])
        totals = {k: sum(r[k] for r in rows.values()) for k in ("trace_s", "lower_s", "compile_s")}
        out[state] = {"wall_s": seconds, "load": load, "totals": totals, "programs": rows}
        _log(
            f"example {example}, {num} anchors, {state}: {seconds:.1f} s; "
            + ", ".join(f"{k} {v:.2f}" for k, v in totals.items())
        )
    return out


def acceptance(rows: list[dict], floor: dict) -> dict:
    """The issue's three time-to-answer checks, where this run measured them."""
    by = {(r["example"], r["anchors"], r["method"]): r["wall_s"] for r in rows}
    jax_s = floor["import_jax"]["seconds"]
    out = {}
    warm = by.get((1, 1024, "cli-warm-cache"))
    if warm is not None:
        limit = WARM_OVER_IMPORT_S + jax_s
        out["warm_cli_example1_1024"] = {"seconds": warm, "limit_s": limit, "met": warm <= limit}
    empty = by.get((1, 1024, "cli-empty-cache"))
    if empty is not None:
        met = empty <= EMPTY_S
        out["empty_cli_example1_1024"] = {"seconds": empty, "limit_s": EMPTY_S, "met": met}
    for example in (1, 3):
        cli = by.get((example, 8192, "cli-warm-cache"))
        scipy = by.get((example, 8192, "scipy-multistart"))
        if cli is not None and scipy is not None:
            out[f"warm_cli_beats_scipy_example{example}_8192"] = {
                "cli_s": cli,
                "scipy_s": scipy,
                "met": cli < scipy,
            }
    return out


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--anchors", type=_ints, default=[1024, 8192], help="e.g. 1024,8192")
    parser.add_argument("--examples", type=_ints, default=[1, 3], help="of 1, 3")
    parser.add_argument("--repeats", type=int, default=2, help="warm runs and floors (best)")
    parser.add_argument(
        "--quick", action="store_true", help="a smoke test: Example 1, 64 anchors, one repeat"
    )
    parser.add_argument(
        "--programs",
        action="store_true",
        help="instead: the command's seconds per compiled program (trace, lower, compile), "
        "empty and warm cache, to results/first_call_programs.json",
    )
    _common.add_output_options(parser, pin=False)
    opts = parser.parse_args(argv)
    _common.apply_output_options(opts, pin=False)
    if opts.quick:
        opts.anchors, opts.examples, opts.repeats = [64], [1], 1
    if set(opts.examples) - {1, 3}:
        parser.error("--examples: 1 and/or 3")
    repeats = max(1, opts.repeats)
    t0 = time.perf_counter()
    if opts.programs:
        with tempfile.TemporaryDirectory(prefix="time-to-answer-") as tmp:
            cases = {
                f"example{e}_{n}": programs(e, n, Path(tmp))
                for e in opts.examples
                for n in opts.anchors
            }
        payload = {
            "benchmark": "first_call_programs",
            "command": " ".join(sys.argv),
            "load_average_before": list(os.getloadavg()),
            "cases": cases,
        }
        path = write_json("first_call_programs", payload)
        for name, case in cases.items():
            for state, run in case.items():
                top = sorted(run["programs"].items(), key=lambda kv: -sum(kv[1].values()))[:8]
                print(f"\n{name}, {state}: {run['wall_s']:.1f} s wall; {run['totals']}")
                for prog, r in top:
                    print(f"  {prog}: " + ", ".join(f"{k} {v:.2f}" for k, v in r.items()))
        print(f"\nwrote {path}")
        return payload
    load_before = os.getloadavg()
    floor = floors(repeats)
    rows = []
    with tempfile.TemporaryDirectory(prefix="time-to-answer-") as tmp:
        for example in opts.examples:
            for num in opts.anchors:
                rows += measure(example, num, repeats, Path(tmp))
    checks = acceptance(rows, floor)
    payload = {
        "benchmark": "time_to_answer",
        "quick": opts.quick,
        "command": " ".join(sys.argv),
        "examples": opts.examples,
        "anchors": opts.anchors,
        "repeats": repeats,
        "what": "wall seconds of fresh processes, start to exit; warm rows the best of repeats",
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "floors": floor,
        "rows": rows,
        "acceptance": checks,
        "wall_s": time.perf_counter() - t0,
    }
    path = write_json("time_to_answer_quick" if opts.quick else "time_to_answer", payload)
    print(
        f"`import jax`: {floor['import_jax']['seconds']:.2f} s, `import dockhomotopy`: "
        f"{floor['import_dockhomotopy']['seconds']:.2f} s\n"
    )
    print(table(rows, ["example", "anchors", "method", "wall_s", "verified", "note"]))
    for name, check in checks.items():
        print(f"\n{name}: {check}")
    print(f"\nwrote {path}")
    return payload


if __name__ == "__main__":
    main()
