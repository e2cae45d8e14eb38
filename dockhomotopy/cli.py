"""The `dockhomotopy` command: reproduce the paper's examples, solve one, or sweep beta.

```
dockhomotopy reproduce --out DIR [--anchors N] [--seed S] [--quick] [--quiet]
dockhomotopy solve --example {1,2,3,orbital,orbital-ode,free-floating,soft,soft-pose}
                   [--beta DEG] [--omega RAD_S] [--c S2] [--anchors N] [--seed S] [--json]
                   [--quiet]
dockhomotopy sweep --beta START:STOP:STEP --out FILE.csv [--anchors N] [--continuation] [--quiet]
                   [--workers N | --scheduler ADDRESS]
```

Built only on the public API (`dockhomotopy` and `dockhomotopy.plot`). Results go to stdout;
progress bars and messages go to stderr (none with `--quiet`, only errors), so `solve --json`
prints nothing but the JSON object. Every output uses the names of the output schema
(`docs/outputs.md`).
"""

from __future__ import annotations

import argparse
import atexit
import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import NoReturn

import jax

import dockhomotopy as dh
from dockhomotopy import check_writable, json_text, write_bytes, write_text

_REPORT = dh.ReproduceReport

# A sweep grid larger than this is almost surely a typo in START:STOP:STEP.
MAX_SWEEP_VALUES = 10_000


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


# `--quiet` sets this: no progress bars or messages on stderr, only errors.
_quiet = False


def _log(message: str) -> None:
    if not _quiet:
        print(message, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- argument types


def _integer(low: int, high: int | None = None) -> Callable[[str], int]:
    # An argument type: an integer >= `low`, and <= `high` where given.
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer >= {low}, got {text!r}"
            ) from None
        if value < low or (high is not None and value > high):
            span = f">= {low}" if high is None else f"in [{low}, {high}]"
            raise argparse.ArgumentTypeError(f"expected an integer {span}, got {value}")
        return value

    return parse


_positive_int = _integer(1)
_count = _integer(0, 1024)


# The largest seed `jax.random.PRNGKey` takes (an int64).
MAX_SEED = 2**63 - 1


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"expected a seed in [0, {MAX_SEED}], got {value}")
    return value


def _finite_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def parse_range(text: str) -> list[float]:
    """The values of START:STOP:STEP: START, START + STEP, ..., up to STOP (included when it
    lands on the grid, to 1e-9 of a step).

    **Arguments:**

    - `text`: e.g. "-180:180:15". STEP must be non-zero and point from START to STOP.

    **Returns:**

    The list of values (a single value when START == STOP).

    Raises `ValueError` with a one-line reason for anything else.
    """
    parts = text.split(":")
    if len(parts) != 3:
        raise ValueError(f"expected START:STOP:STEP (three numbers), got {text!r}")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise ValueError(f"expected START:STOP:STEP with numbers, got {text!r}") from None
    if not all(math.isfinite(x) for x in (start, stop, step)):
        raise ValueError(f"START:STOP:STEP must be finite numbers, got {text!r}")
    if start == stop:
        return [start]
    if step == 0 or (stop - start) * step < 0:
        raise ValueError(f"STEP must be non-zero and go from START towards STOP, got {text!r}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_SWEEP_VALUES:
        raise ValueError(f"{text!r} gives {count} values; at most {MAX_SWEEP_VALUES} allowed")
    # Rounding keeps 0.1-steps printing as 0.3, not 0.30000000000000004.
    return [round(start + i * step, 12) for i in range(count)]


def _range(text: str) -> list[float]:
    try:
        return parse_range(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


# ----------------------------------------------------------------------------- the problems


# The named examples beyond the paper's three: `--example NAME`.
NAMED_EXAMPLES = {
    "orbital": "target in Clohessy-Wiltshire relative motion (closed form), tumbling at omega",
    "orbital-ode": "the same target under two-body gravity, integrated by diffrax, tumbling",
    "free-floating": "Example 1's target, the base floating freely (its centre of mass fixed)",
    "soft": "Example 2's target, pose and velocity matched (Problem 2) with accelerations in "
    "the cost, phi = qdot'qdot + c qddot'qddot",
    "soft-pose": "the same cost and target, pose only (Problem 1)",
}
SOFT_EXAMPLES = ("soft", "soft-pose")


def _example_name(text: str) -> int | str:
    """`--example`: 1, 2 or 3 (the paper's), or a name of `NAMED_EXAMPLES`."""
    if text in ("1", "2", "3"):
        return int(text)
    if text in NAMED_EXAMPLES:
        return text
    choices = ", ".join(["1", "2", "3", *NAMED_EXAMPLES])
    raise argparse.ArgumentTypeError(f"invalid choice: {text} (choose from {choices})")


def _orbital(example: str, omega: float | None):
    """`(problem, args, label)` for a named orbital example at tumble rate omega (rad/s)."""
    omega = 0.05 if omega is None else omega
    make = dh.orbital_example if example == "orbital" else dh.orbital_ode_example
    problem, args = make(omega)
    what = "closed-form CW" if example == "orbital" else "two-body ODE"
    return problem, args, f"Orbital target ({what}, Problem 1, omega = {omega:g} rad/s)"


def _soft(example: str, c: float | None):
    """`(problem, args, label)` for a soft docking example with acceleration weight c (s^2)."""
    c = 1.0 if c is None else c
    kind = 2 if example == "soft" else 1
    problem, args = dh.soft_docking_example(c, problem=kind, example=2)
    what = "pose and velocity" if kind == 2 else "pose"
    return problem, args, f"Soft docking with accelerations (Problem {kind}, {what}, c = {c:g} s^2)"


def _example(
    example: int | str, beta: float | None, omega: float | None = None, c: float | None = None
):
    """`(problem, args, label)` for Example 1 (at beta degrees), 2 or 3, a named orbital
    example (at omega rad/s), the free-floating one (at beta degrees) or a soft docking one
    (acceleration weight c)."""
    if c is not None and example not in SOFT_EXAMPLES:
        raise ValueError(f"--c applies to the soft examples only ({', '.join(SOFT_EXAMPLES)})")
    if example in SOFT_EXAMPLES:
        for flag, value in (("--beta", beta), ("--omega", omega)):
            if value is not None:
                raise ValueError(f"{flag} does not apply to --example {example}")
        if c is not None and not c > 0:
            raise ValueError(f"--c must be > 0 (the acceleration weight, s^2), got {c:g}")
        return _soft(example, c)
    if example == "free-floating":
        if omega is not None:
            raise ValueError(
                "--omega applies to the orbital examples only (orbital, orbital-ode), "
                "not free-floating"
            )
        beta = 45.0 if beta is None else beta
        problem, args = dh.free_floating_example(beta)
        return problem, args, f"Example 1, free-floating base (Problem 1, beta = {beta:g} deg)"
    if isinstance(example, str):
        if beta is not None:
            raise ValueError(f"--beta applies to --example 1 and free-floating only, not {example}")
        return _orbital(example, omega)
    if omega is not None:
        raise ValueError("--omega applies to the orbital examples only (orbital, orbital-ode)")
    if example == 1:
        beta = 45.0 if beta is None else beta
        problem, args = dh.example1(beta)
        return problem, args, f"Example 1 (Problem 1, beta = {beta:g} deg)"
    if beta is not None:
        raise ValueError(
            f"--beta applies to --example 1 only (the target of Example {example} "
            "is fixed by eq. 32)"
        )
    if example == 2:
        problem, args = dh.example2()
        return problem, args, "Example 2 (Problem 2, pose and velocity)"
    problem, args = dh.example3()
    return problem, args, "Example 3 (Problem 2, position and velocity)"


# ----------------------------------------------------------------------------- solve


def _save_figure(fig, path) -> None:
    # Atomically, as every output: an interrupted savefig leaves the old file or none.
    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    write_bytes(path, lambda f: fig.savefig(f, dpi=120, format=fmt))


def _plot_module(what: str):
    # matplotlib is an extra (`dockhomotopy[plot]`): one line before any work, if missing.
    try:
        from . import plot
    except ImportError as e:
        raise ValueError(f"{what}: {e}") from None
    return plot


def _run_solve(ns) -> int:
    if ns.plot is not None:
        check_writable(ns.plot, "--plot")
        _plot_module("--plot")
    if ns.animate is not None:
        _plot_module("--animate").check_animation_path(ns.animate, "--animate")
    problem, args, label = _example(ns.example, ns.beta, ns.omega, ns.c)
    dh.check_solve_fits(ns.anchors, problem)
    key = jax.random.PRNGKey(ns.seed)
    with_beta = ns.example in (1, "free-floating")
    beta = (45.0 if ns.beta is None else ns.beta) if with_beta else None
    meta = {"command": "solve", "example": ns.example, "beta_deg": beta, "seed": ns.seed}
    if ns.example in ("orbital", "orbital-ode"):
        meta["omega"] = float(args["omega"])
    if ns.example in SOFT_EXAMPLES:
        meta["c"] = 1.0 if ns.c is None else ns.c
    report, _, _ = dh.timed_solve(
        label, problem, args, ns.anchors, key, _log, meta, progress=not ns.quiet,
        threads=ns.threads, workers=ns.workers,
    )  # fmt: skip
    if ns.json:
        print(report.to_json())
    else:
        print(label)
        print(report.summary())
    if ns.plot is not None:
        if report.best is None:
            raise ValueError("no solution to plot: no anchor reached one (try more --anchors)")
        from . import plot

        fig = plot.robot_snapshots(problem, report.best.w, args)
        _save_figure(fig, ns.plot)
        _log(f"wrote {ns.plot}")
    if ns.animate is not None:
        if report.best is None:
            raise ValueError("no solution to animate: no anchor reached one (try more --anchors)")
        from . import plot

        plot.animate(problem, report.best.w, args, ns.animate)
        _log(f"wrote {ns.animate}")
    return 0


# ----------------------------------------------------------------------------- sweep


def _executor(ns):
    # Where the units run (None: here), a scheduler reached before any work.
    if ns.workers is not None:
        return dh.ProcessPool(ns.workers)
    if ns.scheduler is not None:
        return dh.dask_client(ns.scheduler)
    return None


def _run_sweep(ns) -> int:
    out = Path(ns.out)
    if out.suffix.lower() == ".json":
        raise ValueError(f"--out {out}: give the CSV path; the JSON is written next to it")
    json_path = out.with_suffix(".json")
    check_writable(out, "--out")
    check_writable(json_path, "--out (its JSON)")
    if ns.plot is not None:
        check_writable(ns.plot, "--plot")
        _plot_module("--plot")
    values = ns.beta
    problem, _ = dh.example1(values[0])
    dh.check_solve_fits(ns.anchors, problem)
    meta = {"command": "sweep", "example": 1, "seed": ns.seed}
    executor = _executor(ns)
    try:
        table = dh.sweep(
            problem,
            dh.example1_args,
            values,
            parameter="beta_deg",
            num_anchors=ns.anchors,
            key=jax.random.PRNGKey(ns.seed),
            continuation=ns.continuation,
            progress=not ns.quiet,
            out=out,
            resume=ns.resume,
            meta=meta,
            executor=executor,
        )
    except KeyboardInterrupt:
        kept = len(dh.SweepTable.from_json(json_path).summaries) if json_path.exists() else 0
        raise KeyboardInterrupt(
            f"{kept} of {len(values)} beta values finished are in {out} and {json_path}; "
            "--resume goes on from there"
        ) from None
    except RuntimeError as e:  # the executor failed (e.g. a unit killed every worker)
        if executor is None:
            raise
        raise ValueError(f"{e}; the finished beta values are in {out}, --resume goes on") from None
    finally:
        if executor is not None:  # the pool shut down, the Dask client closed
            executor.__exit__(*sys.exc_info())
    print(table.summary())
    _log(f"wrote {out} and {json_path}")
    if ns.plot is not None:
        from . import plot

        _save_figure(plot.sweep_plot(table), ns.plot)
        _log(f"wrote {ns.plot}")
    return 0


# ----------------------------------------------------------------------------- reproduce


def _placeholder(path: Path, text: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4))
    fig.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    _save_figure(fig, path)


def _draw_figures(report: dh.ReproduceReport, out: Path, plot) -> list[Path]:
    # Figures 3-6 (the best motion of each case) and Figure 7 (Example 3's zero curve).

    files = []
    for case in report.cases.values():
        path = out / case.paper.filename
        best = case.report.best
        if best is None:
            _placeholder(
                path,
                f"{case.paper.label}: no anchor reached a solution "
                f"({case.report.anchors} anchors); rerun with more --anchors",
            )
        else:
            title = (
                f"Fig. {case.paper.figure} reproduced: {case.paper.label},\n"
                f"final time = {best.t_f:.3f} s, cost = {best.cost:.4g}"
            )
            _save_figure(plot.robot_snapshots(case.problem, best.w, case.args, title=title), path)
        files.append(path)
    zero = report.zero_curve
    if zero["reached"]:
        root = (
            "the cheapest root"
            if zero["solution"] == 0
            else f"the root at t_f = {zero['solution_t_f']:.3f} s"
        )
        turns = zero["alpha_turns"]
        way = f"α turns back {turns} times on the way to α = 1" if turns else "α monotone"
        shape = f"to {root}; {way}"
    else:
        shape = f"no anchor reached a solution; the longest curve, ended by {zero['result']}"
    title = (
        f"Fig. {_REPORT.ZERO_CURVE_FIGURE} reproduced: zero curve of Example 3 from "
        f"anchor #{zero['anchor_index']}\n({shape})"
    )
    names = report.cases["example3"].problem.unknown_names
    path = out / _REPORT.ZERO_CURVE_FILENAME
    _save_figure(plot.zero_curve(report.curve, component="t_f", names=names, title=title), path)
    return files + [path]


def _run_reproduce(ns) -> int:
    plot = _plot_module("reproduce (its figures)")
    out = Path(ns.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a directory")
    for name in _REPORT.filenames(animate=ns.animate):
        check_writable(out / name, "--out")
    default = _REPORT.QUICK_ANCHORS if ns.quick else _REPORT.DEFAULT_ANCHORS
    num = ns.anchors if ns.anchors is not None else default
    report = dh.reproduce(num, seed=ns.seed, quick=ns.quick, log=_log, progress=not ns.quiet)
    out.mkdir(parents=True, exist_ok=True)
    _log(f"[{_REPORT.STAGES}/{_REPORT.STAGES}] figures")
    start = time.perf_counter()
    files = _draw_figures(report, out, plot)
    if ns.animate:
        for case in report.cases.values():
            if case.report.best is not None:
                path = out / case.animation_filename
                plot.animate(case.problem, case.report.best.w, case.args, path)
                files.append(path)
    _log(f"  done ({time.perf_counter() - start:.1f} s)")
    print(report.text())
    write_text(out / "results.md", report.markdown([p.name for p in files]))
    write_text(out / "results.json", json_text(report.to_dict()))
    _log(
        f"wrote {out / 'results.json'}, {out / 'results.md'} and {len(files)} figures "
        f"({report.seconds:.0f} s in all)"
    )
    return 0


# ----------------------------------------------------------------------------- the parser


def _common_options(p, anchors_default, anchors_help) -> None:
    p.add_argument(
        "--anchors", type=_positive_int, default=anchors_default, metavar="N", help=anchors_help
    )
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        metavar="S",
        help="seed of the random anchors (default 0); results repeat for a seed",
    )
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not keep compiled solvers on disk (default: kept in $DOCKHOMOTOPY_CACHE_DIR "
        "or ~/.cache/dockhomotopy/jax; DOCKHOMOTOPY_CACHE=0 is the same; a JAX cache you "
        "configured yourself stays on)",
    )
    p.add_argument(
        "--quiet",
        action="store_true",
        help="no progress bars or messages on stderr, only errors (results still go to stdout)",
    )


def _add_reproduce(p) -> None:
    """The options of `reproduce`."""
    p.add_argument(
        "--out", required=True, metavar="DIR", help="directory for the results (created if missing)"
    )
    _common_options(
        p,
        None,
        f"anchors per case (default {_REPORT.DEFAULT_ANCHORS}, "
        f"or {_REPORT.QUICK_ANCHORS} with --quick)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a smoke test: {_REPORT.QUICK_ANCHORS} anchors per case (unless --anchors is "
        "given); the answers may miss solutions",
    )
    p.add_argument(
        "--animate",
        action="store_true",
        help="also write each case's lowest-cost docking as a GIF (docking_<case>.gif)",
    )


def _add_solve(p) -> None:
    """The options of `solve`."""
    p.add_argument(
        "--example",
        type=_example_name,
        required=True,
        metavar="{1,2,3," + ",".join(NAMED_EXAMPLES) + "}",
        help="1: pose match, target (10t, 10 + 10t, beta) (Problem 1); 2: pose and "
        "velocity match, target (10t, 10 + 10t, t) (Problem 2); 3: position and "
        "velocity match, same target (Problem 2); "
        + "; ".join(
            f"{k}: {v}" + ("" if k in SOFT_EXAMPLES else " (Problem 1)")
            for k, v in NAMED_EXAMPLES.items()
        ),
    )
    p.add_argument(
        "--c",
        type=_finite_float,
        default=None,
        metavar="S2",
        help="the soft examples' acceleration weight c in s^2 (default 1); soft examples only",
    )
    p.add_argument(
        "--beta",
        type=_finite_float,
        default=None,
        metavar="DEG",
        help="Example 1's target orientation in degrees (default 45); Examples 1 and "
        "free-floating only",
    )
    p.add_argument(
        "--omega",
        type=_finite_float,
        default=None,
        metavar="RAD_S",
        help="the orbital examples' tumble rate in rad/s (default 0.05); orbital examples only",
    )
    _common_options(
        p, _REPORT.DEFAULT_ANCHORS, f"number of random anchors (default {_REPORT.DEFAULT_ANCHORS})"
    )
    p.add_argument(
        "--threads",
        type=_positive_int,
        default=None,
        metavar="K",
        help="track K even shares of the anchors at once, one host thread each (default: one "
        "per CPU core, 256 anchors each at least, where the map makes no LAPACK call; 1 "
        "keeps one thread); every anchor gets the answer it gets on one thread",
    )
    p.add_argument(
        "--workers",
        type=_count,
        default=None,
        metavar="K",
        help="track K even shares of the anchors in K worker processes, each pinned to one "
        "core (default: one per core once the process has spent 2 s in warm calls, which one "
        "command of one batch does not; 0: none); every anchor gets the answer it gets on one "
        "thread",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (meta: version, example, beta, seed, anchor box, "
        "homotopy, names and units; anchors, reached, results per code, solutions sorted "
        "by cost with t_f, cost, q_f, w, count, residual, kind) instead of a table; the "
        "schema is docs/schema.json",
    )
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="also draw the lowest-cost motion (robot snapshots) to this PNG file",
    )
    p.add_argument(
        "--animate",
        metavar="GIF",
        default=None,
        help="also write the lowest-cost docking as an animation to this .gif (or .mp4, "
        "with ffmpeg)",
    )


def _add_sweep(p) -> None:
    """The options of `sweep`."""
    p.add_argument(
        "--beta",
        type=_range,
        required=True,
        metavar="START:STOP:STEP",
        help="the beta values in degrees, e.g. -180:180:15",
    )
    _common_options(p, 64, "fresh random anchors per beta (default 64)")
    p.add_argument(
        "--continuation",
        action="store_true",
        help="also start from the previous beta's solutions (natural-parameter continuation)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="go on with the sweep in --out: solve only the beta values it lacks (the CSV "
        "and JSON are rewritten after every beta, so an interrupted sweep keeps what it "
        "finished; the other arguments must be those it was started with)",
    )
    p.add_argument(
        "--out",
        required=True,
        metavar="FILE.csv",
        help="the CSV file; the JSON goes to the same name with .json",
    )
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="also plot t_f and cost of the best solution against beta to this PNG",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="track on N local worker processes, one pinned per core (the output is the "
        "one a run in this process writes)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="track on the Dask cluster whose scheduler is at ADDRESS, e.g. "
        "tcp://10.0.0.5:8786 (needs pip install 'dockhomotopy[distributed]')",
    )


_COMMANDS = (
    (
        "reproduce",
        "reproduce the paper's Examples 1-3 and Figures 3-7",
        "Solve the paper's Examples 1 (beta = 45 and -135 deg), 2 and 3 from many "
        "random anchors, print what was found next to the numbers the paper prints (with the "
        "discrepancies explained), and write results.json, results.md and the figures "
        "fig3_example1_beta45.png, fig4_example1_beta-135.png, fig5_example2.png, "
        "fig6_example3.png and fig7_zero_curve_example3.png into DIR.",
    ),
    (
        "solve",
        "solve one example from many random anchors",
        "Track the homotopy from random anchors for one of the paper's examples "
        "(1, 2, 3) or a named one (orbital: a drifting, tumbling target in orbit; "
        "free-floating: Example 1 with a base that floats freely) "
        "and report the distinct solutions found, sorted by cost.",
    ),
    (
        "sweep",
        "solve Example 1 over a range of beta",
        "Solve Example 1 at each beta of START:STOP:STEP (degrees, STOP included "
        "when it lands on the grid), one compiled solver for all, and write one CSV row per "
        "beta and solution (and a JSON file next to the CSV).",
    ),
)
"""`(name, help, description)` of each command."""


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="dockhomotopy",
        description="Optimal trajectories for a space robot docking with a moving target, by "
        "probability-one homotopy. Compiled solvers are kept on disk for the next run "
        "(see --no-cache).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {dh.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    # Looked up when the parser is built, so that a test can stand in for a command.
    commands = {
        "reproduce": (_add_reproduce, _run_reproduce),
        "solve": (_add_solve, _run_solve),
        "sweep": (_add_sweep, _run_sweep),
    }
    for name, help, description in _COMMANDS:
        add, run = commands[name]
        command = sub.add_parser(name, help=help, description=description)
        add(command)
        command.set_defaults(run=run)
    return parser


class _Interrupts:
    """Ctrl-C that stops the command within `GRACE` seconds.

    Python raises KeyboardInterrupt only when it runs again, and a compiled XLA program
    (or its compilation) cannot be interrupted: the tracker returns to Python every
    quarter of a second or so, but compiling Example 1's tracker takes seconds. The
    signal also wakes a watchdog thread (through `signal.set_wakeup_fd`, which works
    while the main thread waits in C); if the command has not stopped `GRACE` seconds
    later, the watchdog says so and exits with status 130. Outputs are written by atomic
    renames, so that leaves each file old or new, never half written.
    """

    GRACE = 1.5

    def __init__(self):
        self._wakeup = None
        self._interrupted = False
        if threading.current_thread() is not threading.main_thread():
            return
        try:
            read, write = socket.socketpair()
            write.setblocking(False)
            previous = signal.set_wakeup_fd(write.fileno(), warn_on_full_buffer=False)
        except (OSError, ValueError):
            return
        self._wakeup = (read, write, previous)
        threading.Thread(target=self._watch, args=(read,), daemon=True).start()

    def _watch(self, read):
        while True:  # the wakeup fd receives every signal's number; wait for SIGINT
            try:
                data = read.recv(64)
            except OSError:
                return
            if not data:
                return
            if signal.SIGINT in data:
                break
        self._interrupted = True
        time.sleep(self.GRACE)
        if self._wakeup is not None:  # still running (or still exiting)
            os.write(2, b"dockhomotopy: interrupted (a compiled call was still running)\n")
            os._exit(130)

    @property
    def interrupted(self) -> bool:
        """Whether a SIGINT arrived (not merely a KeyboardInterrupt raised in Python)."""
        return self._interrupted

    def close(self):
        # After a Ctrl-C the watchdog stays armed: it also ends an exit that hangs.
        if self._wakeup is None or self._interrupted:
            return
        read, write, previous = self._wakeup
        self._wakeup = None
        signal.set_wakeup_fd(previous)
        read.shutdown(socket.SHUT_RDWR)  # wakes the watchdog (a close would not)
        write.close()
        read.close()


def main(argv: Sequence[str] | None = None) -> int:
    """The `dockhomotopy` command.

    **Arguments:**

    - `argv`: the arguments after the program name; default `sys.argv[1:]`.

    **Returns:**

    The exit status: 0 on success, 2 for bad arguments or outputs that cannot be written
    (one line on stderr, before any work), 130 when interrupted (Ctrl-C).
    """
    parser = _parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    # argparse takes "-180:180:15" for an option; glue such values to their option instead.
    for i in range(len(argv) - 1, 0, -1):
        if argv[i - 1] in ("--beta", "--omega") and argv[i][:1] == "-" and argv[i][1:2].isdigit():
            argv[i - 1 : i + 1] = [f"{argv[i - 1]}={argv[i]}"]
    try:
        ns = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version and argument errors
        return e.code if isinstance(e.code, int) else 0
    global _quiet
    _quiet = ns.quiet
    stop = _Interrupts()
    try:
        dh.use_compile_cache(
            enabled=not ns.no_cache, warn=lambda m: _log(f"dockhomotopy: warning: {m}")
        )
        return ns.run(ns)
    except ValueError as e:
        print(f"dockhomotopy: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:
        print(f"dockhomotopy: interrupted{f': {e}' if e.args else ''}", file=sys.stderr)
        if stop.interrupted:
            # A real Ctrl-C: out now. The interpreter's own exit can crash once XLA was
            # interrupted in the middle of a compilation; every output is already whole.
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        return 130
    finally:
        stop.close()


def run(argv: Sequence[str] | None = None) -> NoReturn:
    """The `dockhomotopy` program (its script, and `python -m dockhomotopy`): `main(argv)`,
    then the process ends at once with its status. The exit handlers (`atexit`) run and the
    standard streams are flushed; what is skipped is Python's teardown of its modules, which
    after `import jax` takes about 0.45 s (`benchmarks/README.md`, "Session 24"). Every
    output file is already closed: the command writes each whole before it returns. Under a
    profiler or a tracer (cProfile, coverage, a debugger), which write their results at the
    usual exit, and where the interpreter has no `atexit._run_exitfuncs`, it exits as usual.
    """
    code = main(argv)
    if sys.getprofile() is not None or sys.gettrace() is not None:
        raise SystemExit(code)
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_exit_handlers is None:
        raise SystemExit(code)
    run_exit_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe (`| head`), a closed stream
            pass
    os._exit(code)


if __name__ == "__main__":
    run()
