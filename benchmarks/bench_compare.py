"""dockhomotopy side by side with what a user would pick instead, from the same starts.

    python benchmarks/bench_compare.py [--anchors 1024] [--quick] [--only NAME[,NAME]]

Three problems, each from anchors drawn uniformly in the problem's default box (q̇(0) and
multipliers in [-1, 1], t_f in [0.5, 3]); every anchor is also the initial guess of the
alternatives:

- `example1`: Example 1, β = 45° (Problem 1, φ = q̇ᵀq̇, 9 unknowns): dockhomotopy
  `track_batch` on one core, and on all cores (`dockhomotopy-cores`: one host device per
  core, `--cores`; `dockhomotopy-threads`: one device, `--cores` threads, not with
  `--quick` unless named by `--only`); `scipy.optimize.root` hybr and lm on the NumPy
  residual (finite-difference Jacobians); optimistix Newton and Levenberg–Marquardt under
  `jax.vmap`; CasADi + IPOPT on the same necessary conditions when `casadi` is installed.
- `weighted`: Problem 1 with φ = q̇ᵀM(q)q̇ (curved extremals, 8 unknowns): dockhomotopy
  against scipy shooting (`solve_ivp` inside `root`, hybr). scipy gets fewer starts
  (`--weighted-scipy-anchors`); rates are per second, so they compare.
- `example3`: Example 3 (Problem 2, soft docking, 10 unknowns): dockhomotopy, scipy hybr,
  optimistix Newton.

Every end point is verified by a fresh evaluation of the JAX residual (‖F‖ ≤ 1e-10, t_f > 0).
The one-core methods (every method but the `-cores` ones) run in a child process pinned to
one CPU (`os.sched_setaffinity`, Linux), so that "one core" means one core: unpinned, XLA's
CPU runtime spreads a single device's kernels over the thread pool of every core, which made
dockhomotopy's one-device run about 30% slower on this 2-core machine, not faster (scipy's
Python loop took the same time either way). Example 1 also reports that unpinned run on one
thread (`dockhomotopy-1-device-unpinned`, in the parent process; not with `--quick`); the
`dockhomotopy-threads` row is what `track_batch` does by default on a single CPU device (one
thread per core, `auto_threads`), and `dockhomotopy-workers` (Examples 1 and 3, not with
`--quick` unless named) tracks in one worker process per core, each pinned to its core
(`workers=`). `--no-pin` runs
everything in one process, as before.
Examples 1 and 3 run in `--repeats` (3; 1 with `--quick`) rounds, each running every method
once (each dockhomotopy row `WARM_CALLS` warm calls, its best kept), and each time is the
method's best round, scipy's multistarts included (CasADi runs in the first round only; on the
weighted problem dockhomotopy's time is the best of `--repeats` warm calls and scipy runs
once: both are slow). The pinned child and this process take turns: each round runs in the
child, then here, so that a one-core row and an all-cores row are measured seconds apart, not
a whole run apart. A slow minute of a shared machine then slows one round of every method
rather than every run of one, and does not decide a ratio.
`--only` takes problem names and/or method names (dockhomotopy, dockhomotopy-threads,
dockhomotopy-workers, scipy-hybr, scipy-lm, optimistix-newton, optimistix-lm,
casadi-ipopt). Writes results/compare.json (results/compare_quick.json with --quick) and
prints Markdown tables.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

import dockhomotopy as dh

# `python benchmarks/bench_compare.py` puts benchmarks/ on the path, not the repository root.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from benchmarks import _common  # noqa: E402
from benchmarks._common import table, write_json  # noqa: E402
from benchmarks._measure import COLUMNS, ratio, summarise  # noqa: E402
from benchmarks._methods import (  # noqa: E402
    casadi_available,
    casadi_ipopt,
    dockhomotopy_track,
    optimistix_solve,
    scipy_root,
    scipy_root_processes,
)
from benchmarks._numpy_residual import (  # noqa: E402
    numpy_args,
    problem1_residual,
    problem2_residual,
    weighted_problem1_residual,
)

PROBLEMS = ("example1", "weighted", "example3")
# Methods that use every core; all others are one-core methods (see the module docstring).
ALL_CORES = (
    "dockhomotopy-cores",
    "dockhomotopy-threads",
    "dockhomotopy-workers",
    "scipy-hybr-cores",
    "dockhomotopy-1-device-unpinned",
)
METHODS = (
    "dockhomotopy",
    "dockhomotopy-cores",
    "dockhomotopy-threads",
    "dockhomotopy-workers",
    "scipy-hybr",
    "scipy-hybr-cores",
    "scipy-lm",
    "optimistix-newton",
    "optimistix-lm",
    "casadi-ipopt",
    "dockhomotopy-1-device-unpinned",
)
# Warm calls of each dockhomotopy row per round (its best is kept): they take a tenth of a
# second, scipy's multistart two seconds.
WARM_CALLS = 3

# The floors: dockhomotopy's verified solutions per second over scipy hybr's.
TARGETS = {"example1": 15.0, "weighted": 20.0}


def _selected(only: set[str] | None, problem: str, method: str, side: str = "both") -> bool:
    # side: "one-core" (the pinned child), "all-cores" (the parent) or "both" (--no-pin).
    del problem  # problems are chosen in main
    if side == "one-core" and method in ALL_CORES:
        return False
    if side == "all-cores" and method not in ALL_CORES:
        return False
    if not only:
        return True
    wanted_methods = only & set(METHODS)
    return not wanted_methods or method in wanted_methods


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def setup(name: str):
    """The problem and its args."""
    if name == "example1":
        return dh.example1(beta_deg=45.0)
    if name == "weighted":
        return dh.weighted_example(kind=1)
    return dh.example3()


def inputs(name: str, num: int):
    """`(problem, args, numpy_args, anchors)`: `num` anchors in the problem's default box
    (`dh.draw_anchors`, key 0), the same for every method."""
    problem, args = setup(name)
    anchors = np.asarray(dh.draw_anchors(problem, num, jax.random.PRNGKey(0)))
    return problem, args, numpy_args(args), anchors


def run_example1(
    num: int, only, repeats: int, notes: list[str], side="both", quick: bool = False
) -> list:
    problem, args, a, anchors = inputs("example1", num)
    plan = [
        ("dockhomotopy", lambda: dockhomotopy_track(problem, args, anchors, repeats=WARM_CALLS)),
        (
            "dockhomotopy-cores",
            lambda: dockhomotopy_track(
                problem,
                args,
                anchors,
                repeats=WARM_CALLS,
                devices=jax.devices(),
                label=f"dockhomotopy-cores ({len(jax.devices())} devices)",
            ),
        ),
        (
            "dockhomotopy-threads",
            lambda: dockhomotopy_track(
                problem,
                args,
                anchors,
                repeats=WARM_CALLS,
                devices=jax.devices()[:1],
                threads=len(jax.devices()),
                label=f"dockhomotopy-threads ({len(jax.devices())} threads, 1 device)",
            ),
        ),
        ("dockhomotopy-workers", _workers_row(problem, args, anchors)),
        (
            "dockhomotopy-1-device-unpinned",
            lambda: dockhomotopy_track(
                problem, args, anchors, repeats=WARM_CALLS, label="dockhomotopy-1-device-unpinned"
            ),
        ),
        (
            "scipy-hybr",
            lambda: scipy_root(problem1_residual, a, anchors, "hybr"),
        ),
        (
            "scipy-hybr-cores",
            lambda: scipy_root_processes(problem1_residual, a, anchors, "hybr", len(jax.devices())),
        ),
        ("scipy-lm", lambda: scipy_root(problem1_residual, a, anchors, "lm")),
        (
            "optimistix-newton",
            lambda: optimistix_solve(problem, args, anchors, "newton", repeats=1),
        ),
        ("optimistix-lm", lambda: optimistix_solve(problem, args, anchors, "lm", repeats=1)),
        ("casadi-ipopt", lambda: casadi_ipopt(a, anchors)),
    ]
    runnable = []
    for name, go in plan:
        if not _selected(only, "example1", name, side):
            continue
        if name == "dockhomotopy-1-device-unpinned" and side == "both":
            continue  # --no-pin: the "dockhomotopy" row is already that run
        if name == "dockhomotopy-1-device-unpinned" and quick and name not in only:
            # The same call as the "dockhomotopy" row, compiled again in this process.
            notes.append("--quick: dockhomotopy-1-device-unpinned left out (--only runs it)")
            continue
        several = ("dockhomotopy-cores", "dockhomotopy-threads", "dockhomotopy-workers")
        if name in (*several, "scipy-hybr-cores") and len(jax.devices()) < 2:
            continue
        if name in ("dockhomotopy-threads", "dockhomotopy-workers") and quick and name not in only:
            continue  # --quick: named with --only, or left out (one more set of programs)
        if name == "casadi-ipopt" and not casadi_available():
            notes.append(
                "example1: casadi-ipopt skipped (casadi not installed: pip install casadi)"
            )
            _log(notes[-1])
            continue
        runnable.append((name, go))
    return _in_rounds("example1", runnable, num, repeats, once=("casadi-ipopt",))


def run_weighted(num: int, num_scipy: int, only, repeats: int, notes: list[str], side="both"):
    with _TURNS.turn():  # one turn: no all-cores row
        return _weighted(num, num_scipy, only, repeats, notes, side)


def _weighted(num, num_scipy, only, repeats, notes, side):
    problem, args, a, anchors = inputs("weighted", num)
    outcomes = []
    if _selected(only, "weighted", "dockhomotopy", side):
        _log(f"weighted: dockhomotopy from {num} starts ...")
        outcomes.append(dockhomotopy_track(problem, args, anchors, repeats=repeats))
    if _selected(only, "weighted", "scipy-hybr", side):
        fewer = anchors[:num_scipy]
        _log(f"weighted: scipy-hybr (solve_ivp shooting) from {fewer.shape[0]} starts ...")
        out = scipy_root(weighted_problem1_residual, a, fewer, "hybr")
        out.note = (out.note + "; " if out.note else "") + "solve_ivp DOP853 rtol=atol=1e-12"
        if fewer.shape[0] < num:
            notes.append(
                f"weighted: scipy-hybr ran the first {fewer.shape[0]} of the {num} anchors "
                "(it is slow); rates are per second, so they compare"
            )
        outcomes.append(out)
    return outcomes


def _workers_row(problem, args, anchors):
    # One worker process per core (`--cores`), each pinned to its core, from the parent.
    count = len(jax.devices())
    return lambda: dockhomotopy_track(
        problem,
        args,
        anchors,
        repeats=WARM_CALLS,
        devices=jax.devices()[:1],
        threads=None,
        workers=count,
        label=f"dockhomotopy-workers ({count} processes)",
    )


def run_example3(
    num: int, only, repeats: int, notes: list[str], side="both", quick: bool = False
) -> list:
    problem, args, a, anchors = inputs("example3", num)
    plan = [
        ("dockhomotopy", lambda: dockhomotopy_track(problem, args, anchors, repeats=WARM_CALLS)),
        ("dockhomotopy-workers", _workers_row(problem, args, anchors)),
        ("scipy-hybr", lambda: scipy_root(problem2_residual, a, anchors, "hybr")),
        (
            "optimistix-newton",
            lambda: optimistix_solve(problem, args, anchors, "newton", repeats=1),
        ),
    ]
    plan = [(name, go) for name, go in plan if _selected(only, "example3", name, side)]
    if len(jax.devices()) < 2 or (quick and "dockhomotopy-workers" not in (only or ())):
        plan = [(name, go) for name, go in plan if name != "dockhomotopy-workers"]
    return _in_rounds("example3", plan, num, repeats)


def _in_rounds(problem_name, plan, num, repeats, once=()) -> list:
    # Every method of `plan` once per round, `repeats` rounds, keeping each method's best
    # run: a slow minute of a shared machine then slows one round of every method, rather
    # than all the repeats of one method. Compile time is the first round's; methods in
    # `once` (slow) run in the first round only.
    best: dict = {}
    for r in range(repeats):
        with _TURNS.turn():
            for name, go in plan:
                if r and name in once:
                    continue
                _log(f"{problem_name}: {name} from {num} starts (round {r + 1}/{repeats}) ...")
                out = go()
                if name not in best:
                    best[name] = out
                elif out.run_s < best[name].run_s:
                    best[name].run_s = out.run_s
    return list(best.values())


def _order(outcome) -> int:
    # Rows in the order of METHODS (labels may carry a suffix, e.g. "(2 devices)").
    name = outcome.method.split(" ")[0]
    return METHODS.index(name) if name in METHODS else len(METHODS)


def run_problems(problems, num, num_scipy, only, repeats, notes, side, quick=False) -> dict:
    """The outcomes of the selected methods on each problem, for one side."""
    runs = {}
    if "example1" in problems:
        runs["example1"] = run_example1(num, only, repeats, notes, side, quick)
    if "weighted" in problems:
        runs["weighted"] = run_weighted(num, num_scipy, only, repeats, notes, side)
    if "example3" in problems:
        runs["example3"] = run_example3(num, only, repeats, notes, side, quick)
    return runs


class _Turns:
    """Takes turns between the pinned child (the one-core methods) and the parent (the
    all-cores methods): each round of a problem runs in the child, then in the parent, so
    that the two sides of a ratio are measured seconds apart, not a whole run apart. Both
    sides go through the same turns (`run_problems` with the same problems and repeats);
    alone (`--no-pin`) a turn is a no-op."""

    def __init__(self, read=None, write=None, child: bool = False):
        self.read, self.write, self.child = read, write, child

    @contextlib.contextmanager
    def turn(self):
        if self.read is None:  # one process
            yield
        elif self.child:  # wait for the parent's word, run, and say so
            if self.read.readline().strip() != "go":
                raise RuntimeError("bench_compare: the parent stopped taking turns")
            yield
            self.write.write("done\n")
            self.write.flush()
        else:  # the child's round first, then the parent's
            self.write.write("go\n")
            self.write.flush()
            if self.read.readline().strip() != "done":
                raise RuntimeError("bench_compare: the pinned one-core run ended early")
            yield


_TURNS = _Turns()


def _start_child(argv, out: Path):
    # This script again, pinned to one CPU before JAX starts, running the one-core methods
    # in turns with this process (two pipes of its own: IPOPT writes to stdout).
    child_reads, parent_writes = os.pipe()
    parent_reads, child_writes = os.pipe()
    cmd = [sys.executable, str(Path(__file__).resolve()), *argv, "--child-out", str(out)]
    child = subprocess.Popen(
        [*cmd, "--child-turns", f"{child_reads},{child_writes}"],
        stdout=sys.stderr,
        pass_fds=(child_reads, child_writes),
    )
    os.close(child_reads)
    os.close(child_writes)
    return child, _Turns(os.fdopen(parent_reads, "r"), os.fdopen(parent_writes, "w")), cmd


def _end_child(child, turns: _Turns, cmd, out: Path) -> tuple[dict, list[str]]:
    turns.write.close()
    if child.wait() != 0:
        raise RuntimeError(f"the pinned one-core run failed: {' '.join(cmd)}")
    turns.read.close()
    with open(out, "rb") as f:
        return pickle.load(f)


def _labelled(rows, method: str) -> str | None:
    # The label of `method`'s row (labels may carry a suffix, e.g. "(2 devices)"), if run.
    return next((x["method"] for x in rows if x["method"].startswith(method)), None)


def _ratios(sections: dict) -> dict:
    """Verified solutions per second of dockhomotopy over scipy hybr, per problem."""
    ratios = {}
    for name, rows in sections.items():
        r = ratio(rows, "dockhomotopy", "scipy-hybr")
        ratios[name] = {"dockhomotopy_over_scipy_hybr": r, "target": TARGETS.get(name)}
        cores = _labelled(rows, "dockhomotopy-cores")
        threads = _labelled(rows, "dockhomotopy-threads")
        workers = _labelled(rows, "dockhomotopy-workers")
        if workers:
            ratios[name]["workers_over_one_core"] = ratio(rows, workers, "dockhomotopy")
            ratios[name]["workers_over_scipy_hybr_one_core"] = ratio(rows, workers, "scipy-hybr")
        if threads:
            ratios[name]["threads_over_one_core"] = ratio(rows, threads, "dockhomotopy")
            # What a plain process gets by default (`track_batch`'s `auto_threads`: one
            # thread per core on its one CPU device), against scipy on one core.
            ratios[name]["threads_over_scipy_hybr_one_core"] = ratio(rows, threads, "scipy-hybr")
        scipy_cores = _labelled(rows, "scipy-hybr-cores")
        if cores:
            ratios[name]["all_cores_over_scipy_hybr_one_core"] = ratio(rows, cores, "scipy-hybr")
        if cores and scipy_cores:
            ratios[name]["all_cores_over_scipy_hybr_all_cores"] = ratio(rows, cores, scipy_cores)
    return ratios


# The ratios printed under each table, as `_ratios` names them.
_RATIO_LABELS = {
    "all_cores_over_scipy_hybr_one_core": "dockhomotopy on all cores / scipy-hybr (one process)",
    "all_cores_over_scipy_hybr_all_cores": (
        "dockhomotopy on all cores / scipy-hybr on as many processes"
    ),
    "threads_over_one_core": "dockhomotopy on one thread per core / on one pinned core",
    "threads_over_scipy_hybr_one_core": (
        "dockhomotopy on one thread per core (the default on one CPU device) / scipy-hybr on "
        "one core"
    ),
    "workers_over_one_core": "dockhomotopy in one pinned worker process per core / on one "
    "pinned core",
    "workers_over_scipy_hybr_one_core": "dockhomotopy in one pinned worker process per core / "
    "scipy-hybr on one core",
}


def _print_tables(payload: dict) -> None:
    """The Markdown table, ratios and notes of each problem."""
    sections, ratios, notes = payload["sections"], payload["ratios"], payload["notes"]
    for name, rows in sections.items():
        print(f"\n### {name}: {payload['problems'][name]}\n")
        print(table(rows, COLUMNS))
        r = ratios[name]["dockhomotopy_over_scipy_hybr"]
        if r is not None:
            target = TARGETS.get(name)
            goal = f" (target >= {target:g}x)" if target else ""
            print(f"\ndockhomotopy / scipy-hybr verified solutions per second: {r:.3g}x{goal}")
        for key, label in _RATIO_LABELS.items():
            value = ratios[name].get(key)
            if value is not None:
                print(f"{label}: {value:.3g}x")
    for note in notes:
        print(f"\nnote: {note}")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--anchors", type=int, default=1024, help="starts per problem")
    parser.add_argument(
        "--weighted-scipy-anchors", type=int, default=128, help="starts for scipy on `weighted`"
    )
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test")
    parser.add_argument("--only", default="", help="comma-separated problem/method names")
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="rounds of Examples 1 and 3 (each method once per round, its best round kept) "
        "and warm calls of dockhomotopy on the weighted problem (its scipy row runs once); "
        "default 3, or 1 with --quick",
    )
    _common.add_output_options(parser, pin=False)  # its own --no-pin: see above
    parser.add_argument(
        "--cores",
        type=int,
        default=os.cpu_count() or 1,
        help="host devices for dockhomotopy-cores, and threads for dockhomotopy-threads "
        "(default: all cores)",
    )
    parser.add_argument(
        "--no-pin",
        action="store_true",
        help="run the one-core methods in this process, unpinned (see above)",
    )
    parser.add_argument("--child-out", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--child-turns", default=None, help=argparse.SUPPRESS)
    return parser


def main(argv=None):
    parser = _parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    opts = parser.parse_args(argv)
    pin = not opts.no_pin and _common.can_pin()
    if opts.child_out:
        _common.pin_to_one_cpu()  # the child: before JAX starts its CPU backend
    elif opts.cores > 1:
        # Before JAX starts its CPU backend: one host device per core.
        jax.config.update("jax_num_cpu_devices", opts.cores)
    only = {s.strip() for s in opts.only.split(",") if s.strip()}
    unknown = only - set(PROBLEMS) - set(METHODS)
    if unknown:
        parser.error(f"--only: unknown names {sorted(unknown)}; choose from {PROBLEMS + METHODS}")
    _common.apply_output_options(opts, pin=False)
    num = 8 if opts.quick else opts.anchors
    num_scipy = min(2 if opts.quick else opts.weighted_scipy_anchors, num)
    repeats = max(1, opts.repeats if opts.repeats is not None else (1 if opts.quick else 3))

    notes: list[str] = []
    t0 = time.perf_counter()
    problems = [p for p in PROBLEMS if p in (only & set(PROBLEMS) or set(PROBLEMS))]
    global _TURNS
    if opts.child_out:
        read, write = (int(fd) for fd in opts.child_turns.split(","))
        _TURNS = _Turns(os.fdopen(read, "r"), os.fdopen(write, "w"), child=True)
        runs = run_problems(problems, num, num_scipy, only, repeats, notes, "one-core", opts.quick)
        with open(opts.child_out, "wb") as f:
            pickle.dump((runs, notes), f)
        return None
    if pin:
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "one_core.pkl"
            child, _TURNS, cmd = _start_child(argv, out)
            mine: list[str] = []
            try:
                more = run_problems(
                    problems, num, num_scipy, only, repeats, mine, "all-cores", opts.quick
                )
                runs, notes = _end_child(child, _TURNS, cmd, out)
            finally:
                _TURNS = _Turns()
                if child.poll() is None:  # this side failed: the child waits for a turn
                    child.kill()
                    child.wait()
            notes.extend(mine)
        _log(f"one-core methods ran pinned to one CPU, in turns ({time.perf_counter() - t0:.0f} s)")
        for name, outcomes in more.items():
            runs.setdefault(name, []).extend(outcomes)
    else:
        runs = run_problems(problems, num, num_scipy, only, repeats, notes, "both", opts.quick)
        notes.append("--no-pin: the one-core methods ran unpinned, in one process")
    sections = {}
    for name, outcomes in runs.items():
        if outcomes:
            problem, args = setup(name)
            sections[name] = summarise(problem, args, sorted(outcomes, key=_order))

    ratios = _ratios(sections)
    payload = {
        "benchmark": "compare",
        "quick": opts.quick,
        "anchors": num,
        "weighted_scipy_anchors": num_scipy,
        "verification": "||F(w)|| <= 1e-10 by a fresh JAX residual evaluation, t_f > 0",
        "problems": {
            "example1": "Example 1, beta = 45 deg, Problem 1, phi = qdot^T qdot, 9 unknowns",
            "weighted": "Problem 1, phi = qdot^T M(q) qdot, position match (m = 2), 8 unknowns",
            "example3": "Example 3, Problem 2 (soft docking), 10 unknowns",
        },
        "sections": sections,
        "ratios": ratios,
        "notes": notes,
        "one_core_pinned": pin,
        "wall_s": time.perf_counter() - t0,
    }
    path = write_json("compare_quick" if opts.quick else "compare", payload)
    _print_tables(payload)
    print(f"\nwrote {path}")
    return payload


if __name__ == "__main__":
    main()
