"""The `dockhomotopy` command: reproduce the paper's examples, solve one, or sweep beta.

```
dockhomotopy reproduce --out DIR [--anchors N] [--seed S] [--quick]
dockhomotopy solve --example {1,2,3} [--beta DEG] [--anchors N] [--seed S] [--json]
dockhomotopy sweep --beta START:STOP:STEP --out FILE.csv [--anchors N] [--continuation]
```

Built only on the public API (`dockhomotopy` and `dockhomotopy.plot`). Results go to stdout;
progress and messages go to stderr, so `solve --json` prints nothing but the JSON object.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import socket
import sys
import textwrap
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import dockhomotopy as dh

from . import _paper
from ._files import check_writable, write_bytes, write_text
from ._homotopy._memory import check_fits

DEFAULT_ANCHORS = 200
QUICK_ANCHORS = 32
# A sweep grid larger than this is almost surely a typo in START:STOP:STEP.
MAX_SWEEP_VALUES = 10_000


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- argument types


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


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


def _example(example: int, beta: float | None):
    """`(problem, args, label)` for Example 1 (at beta degrees), 2 or 3."""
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


def _timed_solve(label: str, problem, args, num_anchors: int, key, **kwargs):
    _log(
        f"  {label}: tracking {num_anchors} anchors ({problem.num_unknowns} unknowns; "
        "the first run of a problem compiles its solver) ..."
    )
    start = time.perf_counter()
    anchors = dh.solve_anchors(problem, args, num_anchors, key, **kwargs)
    report = dh.solve(problem, args, anchors=anchors, **kwargs)
    seconds = time.perf_counter() - start
    best = report.best
    found = f"best t_f = {best.t_f:.6f} s, cost {best.cost:.6g}" if best else "no solution"
    _log(
        f"  {label}: {report.reached}/{report.anchors} reached a solution, "
        f"{len(report.solutions)} distinct; {found} ({seconds:.1f} s)"
    )
    return report, anchors, seconds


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


def _check_fits(num: int, problem, record: int = 0) -> None:
    # Before anchors are drawn: `solve --anchors 100000000` allocated 10.8 GB, then died.
    # Besides the tracker's results, `solve` keeps about 6 n + 10 numbers per anchor.
    n = problem.num_unknowns
    check_fits(num, n, record, extra_per_lane=8 * (6 * n + 10), what=f"--anchors {num}: a run")


def _run_solve(ns) -> int:
    if ns.plot is not None:
        check_writable(ns.plot, "--plot")
        _plot_module("--plot")
    problem, args, label = _example(ns.example, ns.beta)
    _check_fits(ns.anchors, problem)
    key = jax.random.PRNGKey(ns.seed)
    report, _, _ = _timed_solve(label, problem, args, ns.anchors, key)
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
    return 0


# ----------------------------------------------------------------------------- sweep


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
    _check_fits(ns.anchors, problem)
    meta = {"command": "sweep", "example": 1, "seed": ns.seed}
    try:
        table = dh.sweep(
            problem,
            dh.example1_args,
            values,
            parameter="beta_deg",
            num_anchors=ns.anchors,
            key=jax.random.PRNGKey(ns.seed),
            continuation=ns.continuation,
            progress=True,
            out=out,
            resume=ns.resume,
            meta=meta,
        )
    except KeyboardInterrupt:
        kept = len(dh.SweepTable.from_json(json_path).summaries) if json_path.exists() else 0
        raise KeyboardInterrupt(
            f"{kept} of {len(values)} beta values finished are in {out} and {json_path}; "
            "--resume goes on from there"
        ) from None
    best = {row["beta_deg"]: row for row in table.best()}
    print(f"{'beta [deg]':>10} {'reached':>9} {'distinct':>8} {'t_f [s]':>10} {'cost':>12}  kind")
    for summary in table.summaries:
        beta = summary["beta_deg"]
        distinct = sum(1 for row in table.rows if row["beta_deg"] == beta)
        row = best.get(beta)
        found = f"{row['tf']:>10.6f} {row['cost']:>12.6g}  {row['kind']}" if row else "no solution"
        print(f"{beta:>10g} {summary['reached']:>4}/{summary['anchors']:<4} {distinct:>8} {found}")
    _log(f"wrote {out} and {json_path}")
    if ns.plot is not None:
        from . import plot

        _save_figure(plot.sweep_plot(table), ns.plot)
        _log(f"wrote {ns.plot}")
    return 0


# ----------------------------------------------------------------------------- reproduce


@dataclasses.dataclass
class _Case:
    paper: _paper.PaperCase
    problem: Any
    args: Any
    report: Any = None
    anchors: Any = None
    seconds: float = 0.0


def _square_system(problem2, best, args, paper_tf: float, span=(0.75, 3.0), step=0.05):
    """Example 2's six conditions as the paper's square system, followed through our root.

    At our solution, find which of the six conditions is dependent; then, for fixed t_f
    stepped away from ours in both directions, solve the independent ones for q_dot(0) by
    Levenberg-Marquardt from the previous point (natural-parameter continuation in t_f) and
    check that all six hold. This traces the curve of solutions the square system has.

    Returns `(rank_report, points)`: points are dicts with `tf`, `cost`, `residual` (of all
    six conditions), sorted by t_f, and include `paper_tf`.
    """
    full, _ = dh.example2(independent=False)
    square = dh.TrivialDockingProblem(full)
    unknowns = problem2.split(jnp.asarray(best.w))
    rank = dh.terminal_rank(full, unknowns.qdot0, unknowns.t_f, args)
    keep = jnp.array(
        [i for i, name in enumerate(full.condition_names) if name not in rank.dependent]
    )
    solver = optx.LevenbergMarquardt(rtol=1e-12, atol=1e-12)

    @jax.jit
    def solve_at(qdot0, t_f):
        fn = lambda q, t: square.residual(jnp.append(q, t), args)[keep]
        sol = optx.least_squares(fn, solver, qdot0, t_f, max_steps=100, throw=False)
        z = jnp.append(sol.value, t_f)
        return sol.value, jnp.linalg.norm(square.residual(z, args)), square.cost(z, args)

    t0 = float(unknowns.t_f)
    points = []
    for stop, sign in ((span[0], -1.0), (span[1], 1.0)):
        grid = list(np.arange(t0, stop + sign * 1e-9, sign * step)[1:])
        if (paper_tf - t0) * sign > 0:
            grid = sorted(grid + [paper_tf], reverse=sign < 0)
        qdot0 = unknowns.qdot0
        for t_f in [t0] + grid:
            qdot0, norm, cost = solve_at(qdot0, jnp.asarray(t_f))
            norm = float(norm)
            if not (math.isfinite(norm) and norm <= 1e-10):
                break  # the branch turned back in t_f, or the solve lost it
            points.append({"tf": float(t_f), "cost": float(cost), "residual": norm})
    unique = {round(p["tf"], 12): p for p in points}
    return rank, [unique[k] for k in sorted(unique)]


def _alpha_turns(alpha: np.ndarray) -> int:
    d = np.sign(np.diff(alpha))
    d = d[d != 0]
    return int(np.sum(d[1:] != d[:-1]))


def _pick_zero_curve(report):
    """The recorded curve of a path to the best solution with the most alpha turning points
    (the most telling Figure 7); failing any solution, the longest curve tracked."""
    curves = report.track.curve
    count = np.asarray(curves.count)
    alpha = np.asarray(curves.alpha)
    candidates = report.best.anchors if report.best is not None else np.arange(count.size)
    turns = [
        (_alpha_turns(alpha[i, : count[i]]), float(np.asarray(report.track.arclength)[i]), int(i))
        for i in candidates
    ]
    _, _, index = max(turns)
    return index, jax.tree_util.tree_map(lambda x: x[index], curves)


def _dumps(payload: Any) -> str:
    """JSON text, with NumPy scalars and arrays as plain numbers and lists."""

    def default(x):
        if isinstance(x, np.generic):
            return x.item()
        if isinstance(x, (np.ndarray, jax.Array)):
            return np.asarray(x).tolist()
        raise TypeError(f"not JSON serialisable: {type(x)}")

    return json.dumps(payload, indent=2, default=default)


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _table_rows(cases: list[_Case]) -> list[list[str]]:
    rows = []
    for case in cases:
        best = case.report.best
        printed = case.paper.printed_tf
        if best is None:
            match = "no solution"
        elif printed is None:
            match = "(none printed)"
        else:
            match = "yes" if _paper.matches_printed(best.t_f, printed) else "no"
        rows.append(
            [
                case.paper.label,
                str(case.paper.figure),
                _fmt(printed),
                _fmt(best.t_f if best else None, 6),
                _fmt(best.cost if best else None, 4),
                best.kind if best else "-",
                f"{case.report.reached}/{case.report.anchors}",
                str(case.report.at_bound) if case.report.homotopy == "bounded" else "-",
                str(len(case.report.solutions)),
                case.report.homotopy + (", scaled" if case.report.scaling is not None else ""),
                match,
            ]
        )
    return rows


_HEADER = [
    "case",
    "fig.",
    "paper t_f [s]",
    "our t_f [s]",
    "cost",
    "kind",
    "reached",
    "at bound",
    "distinct",
    "homotopy",
    "match",
]


def _text_table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in [_HEADER] + rows) for i in range(len(_HEADER))]
    line = lambda r: "  ".join(
        c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))
    )
    return "\n".join([line(_HEADER), line(["-" * w for w in widths])] + [line(r) for r in rows])


def _markdown_table(rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(_HEADER) + " |", "|" + "---|" * len(_HEADER)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _placeholder(path: Path, text: str) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6, 4))
    fig.text(0.5, 0.5, text, ha="center", va="center", wrap=True)
    _save_figure(fig, path)


def _notes(cases: dict[str, _Case], square, zero) -> list[str]:
    notes = []
    report45 = cases["example1_beta45"].report
    b45, b135 = report45.best, cases["example1_beta-135"].report.best
    if b45 is not None and b135 is not None:
        printed = _paper.EXAMPLE1_BETA45.printed_tf
        near = [s for s in report45.solutions if _paper.matches_printed(s.t_f, printed)]
        if near:
            near = (
                f"A solution with Fig. 3's {printed} s was also reached at beta = 45 deg "
                f"(cost {near[0].cost:.4f}, against {b45.cost:.4f})."
            )
        else:
            found = ", ".join(f"{s.t_f:.4f} s" for s in report45.solutions[:6])
            near = (
                f"No anchor reached a solution with Fig. 3's {printed} s at beta = 45 deg "
                f"(final times reached: {found})."
            )
        notes.append(
            _paper.EXAMPLE1_NOTE.format(tf45=f"{b45.t_f:.4f}", tf135=f"{b135.t_f:.4f}", near=near)
        )
    best2 = cases["example2"].report.best
    if best2 is not None and square is not None:
        rank, points = square
        if len(points) > 1:
            low = min(points, key=lambda p: p["cost"])
            paper = [p for p in points if p["tf"] == _paper.EXAMPLE2.printed_tf]
            curve = (
                f"Following the square system's solution curve through our root in t_f "
                f"(Levenberg-Marquardt at each fixed t_f), all six conditions hold to "
                f"1e-10 from t_f = {points[0]['tf']:.3f} s to {points[-1]['tf']:.3f} s, "
                f"and the cost along it is lowest, {low['cost']:.4f}, at t_f = "
                f"{low['tf']:.3f} s."
            )
            if paper:
                curve += (
                    f" At the paper's {_paper.EXAMPLE2.printed_tf} s the square system "
                    f"is solved too, at cost {paper[0]['cost']:.4f}: the paper's "
                    "'trivial' solve returned one point of this curve, not its optimum."
                )
        else:
            curve = "The square system could not be followed away from our root."
        notes.append(
            _paper.EXAMPLE2_NOTE.format(
                rank=rank.rank,
                num=rank.num_conditions,
                smin=float(np.min(rank.singular_values)),
                dependent=", ".join(rank.dependent) or "none",
                tf=f"{best2.t_f:.4f}",
                cost=f"{best2.cost:.4f}",
                curve=curve,
            )
        )
    ex3 = cases["example3"]
    if zero["reached"]:
        curve = (
            f"Fig. 7 plots alpha against arc length along the zero curve from anchor "
            f"#{zero['anchor_index']}: alpha turns back {zero['alpha_turns']} times on "
            "the way to alpha = 1, which is why continuation in alpha alone would fail."
        )
    else:
        curve = (
            f"No anchor reached a solution ({ex3.report.anchors} tried; more --anchors "
            f"help), so Fig. 7 shows the longest curve tracked, which ends with "
            f"{zero['result']}."
        )
    notes.append(_paper.EXAMPLE3_NOTE.format(n=ex3.problem.num_unknowns, curve=curve))
    notes.append(_paper.SEARCH_NOTE)
    notes.append(_paper.PROBLEM2_NOTE)
    return notes


def _run_reproduce(ns) -> int:
    plot = _plot_module("reproduce (its figures)")

    out = Path(ns.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out}: is a file, not a directory")
    names = ["results.json", "results.md", *(c.filename for c in _paper.CASES)]
    for name in names + [_paper.ZERO_CURVE_FILENAME]:
        check_writable(out / name, "--out")
    num = ns.anchors if ns.anchors is not None else (QUICK_ANCHORS if ns.quick else DEFAULT_ANCHORS)
    key = jax.random.PRNGKey(ns.seed)
    started = time.perf_counter()
    stages = 6

    problem1, args45 = dh.example1(45.0)
    problem2, args2 = dh.example2()
    problem3, args3 = dh.example3()
    cases = {
        c.paper.key: c
        for c in (
            _Case(_paper.EXAMPLE1_BETA45, problem1, args45),
            _Case(_paper.EXAMPLE1_BETA_M135, problem1, dh.example1_args(-135.0)),
            _Case(_paper.EXAMPLE2, problem2, args2),
            _Case(_paper.EXAMPLE3, problem3, args3),
        )
    }
    # Example 3's paths are recorded (the whole step budget fits) to draw Figure 7 from the
    # same batch, rather than compiling a second, single-path tracker.
    record = dataclasses.replace(dh.BOUNDED_OPTIONS, record=dh.BOUNDED_OPTIONS.max_steps)
    for case in cases.values():
        _check_fits(num, case.problem, record.record if case.paper is _paper.EXAMPLE3 else 0)
    out.mkdir(parents=True, exist_ok=True)
    _log(f"dockhomotopy reproduce: {num} anchors per case, seed {ns.seed}, into {out}")
    for stage, case in enumerate(cases.values(), start=1):
        _log(f"[{stage}/{stages}] {case.paper.label}")
        kwargs = {"options": record} if case.paper is _paper.EXAMPLE3 else {}
        case.report, case.anchors, case.seconds = _timed_solve(
            case.paper.label, case.problem, case.args, num, jax.random.fold_in(key, stage), **kwargs
        )

    _log(f"[5/{stages}] Example 2 as the paper's square system: rank, solution curve")
    start = time.perf_counter()
    square = None
    if cases["example2"].report.best is not None:
        square = _square_system(
            problem2, cases["example2"].report.best, args2, _paper.EXAMPLE2.printed_tf
        )
    square_seconds = time.perf_counter() - start
    _log(f"  done ({square_seconds:.1f} s)")

    _log(f"[6/{stages}] figures")
    start = time.perf_counter()
    files = []
    for case in cases.values():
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
    ex3 = cases["example3"]
    index, curve = _pick_zero_curve(ex3.report)
    count = int(curve.count)
    alpha = np.asarray(curve.alpha)[:count]
    zero = {
        "anchor_index": index,
        "anchor": np.asarray(ex3.anchors[index]).tolist(),
        "result": str(ex3.report.track.result_names()[index]),
        # The curve was picked among the paths to the best solution whenever there is one.
        "reached": ex3.report.best is not None,
        "points": count,
        "arclength": float(np.asarray(ex3.report.track.arclength)[index]),
        "alpha_turns": _alpha_turns(alpha),
        "s": np.asarray(curve.s)[:count].tolist(),
        "alpha": alpha.tolist(),
        "tf": np.asarray(curve.w)[:count, -1].tolist(),
    }
    path = out / _paper.ZERO_CURVE_FILENAME
    if zero["reached"]:
        shape = f"alpha turns back {zero['alpha_turns']} times on the way to alpha = 1"
    else:
        shape = f"no anchor reached a solution; the longest curve, ended by {zero['result']}"
    title = (
        f"Fig. {_paper.ZERO_CURVE_FIGURE} reproduced: zero curve of Example 3 from "
        f"anchor #{index}\n({shape})"
    )
    _save_figure(
        plot.zero_curve(curve, component="t_f", names=problem3.unknown_names, title=title), path
    )
    files.append(path)
    _log(f"  done ({time.perf_counter() - start:.1f} s)")

    rows = _table_rows(list(cases.values()))
    notes = _notes(cases, square, zero)
    total = time.perf_counter() - started
    quick = " (--quick)" if ns.quick else ""
    header = f"dockhomotopy reproduce{quick}: {num} anchors per case, seed {ns.seed}, {total:.0f} s"

    print(header)
    print(_text_table(rows))
    print()
    for note in notes:
        print(textwrap.fill(note, 100))
        print()

    md = [f"# {header}", "", _markdown_table(rows), ""]
    md += [note + "\n" for note in notes]
    md += ["## Figures", ""] + [f"![{p.stem}]({p.name})" for p in files] + [""]
    write_text(out / "results.md", "\n".join(md))

    payload = {
        "version": dh.__version__,
        "anchors": num,
        "seed": ns.seed,
        "quick": bool(ns.quick),
        "seconds": total,
        "cases": {
            k: {
                "label": c.paper.label,
                "figure": c.paper.figure,
                "paper_tf": c.paper.printed_tf,
                "matches_paper": (
                    c.report.best is not None
                    and _paper.matches_printed(c.report.best.t_f, c.paper.printed_tf)
                ),
                "num_unknowns": c.problem.num_unknowns,
                "unknown_names": list(c.problem.unknown_names),
                "seconds": c.seconds,
                "figure_file": c.paper.filename,
                "report": c.report.to_dict(),
            }
            for k, c in cases.items()
        },
        "example2_square_system": None
        if square is None
        else {
            "rank": square[0].rank,
            "num_conditions": square[0].num_conditions,
            "singular_values": np.asarray(square[0].singular_values).tolist(),
            "independent": list(square[0].independent),
            "dependent": list(square[0].dependent),
            "curve": square[1],
            "seconds": square_seconds,
        },
        "zero_curve_example3": zero | {"figure_file": _paper.ZERO_CURVE_FILENAME},
        "notes": notes,
    }
    write_text(out / "results.json", _dumps(payload))
    _log(
        f"wrote {out / 'results.json'}, {out / 'results.md'} and {len(files)} figures "
        f"({total:.0f} s in all)"
    )
    return 0


# ----------------------------------------------------------------------------- the parser


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="dockhomotopy",
        description="Optimal trajectories for a space robot docking with a moving target, by "
        "probability-one homotopy. Set JAX_COMPILATION_CACHE_DIR to "
        "reuse compiled solvers between runs.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {dh.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def common(p, anchors_default, anchors_help):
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

    p = sub.add_parser(
        "reproduce",
        help="reproduce the paper's Examples 1-3 and Figures 3-7",
        description="Solve the paper's Examples 1 (beta = 45 and -135 deg), 2 and 3 from many "
        "random anchors, print what was found next to the numbers the paper prints (with the "
        "discrepancies explained), and write results.json, results.md and the figures "
        "fig3_example1_beta45.png, fig4_example1_beta-135.png, fig5_example2.png, "
        "fig6_example3.png and fig7_zero_curve_example3.png into DIR.",
    )
    p.add_argument(
        "--out", required=True, metavar="DIR", help="directory for the results (created if missing)"
    )
    common(
        p, None, f"anchors per case (default {DEFAULT_ANCHORS}, or {QUICK_ANCHORS} with --quick)"
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"a smoke test: {QUICK_ANCHORS} anchors per case and fewer starts for "
        "the Example 2 check; the answers may miss solutions",
    )
    p.set_defaults(run=_run_reproduce)

    p = sub.add_parser(
        "solve",
        help="solve one example from many random anchors",
        description="Track the homotopy from random anchors for one of the paper's examples "
        "and report the distinct solutions found, sorted by cost.",
    )
    p.add_argument(
        "--example",
        type=int,
        choices=(1, 2, 3),
        required=True,
        help="1: pose match, target (10t, 10 + 10t, beta) (Problem 1); 2: pose and "
        "velocity match, target (10t, 10 + 10t, t) (Problem 2); 3: position and "
        "velocity match, same target (Problem 2)",
    )
    p.add_argument(
        "--beta",
        type=_finite_float,
        default=None,
        metavar="DEG",
        help="Example 1's target orientation in degrees (default 45); Example 1 only",
    )
    common(p, DEFAULT_ANCHORS, f"number of random anchors (default {DEFAULT_ANCHORS})")
    p.add_argument(
        "--json",
        action="store_true",
        help="print one JSON object (anchors, reached, results per code, solutions "
        "sorted by cost with tf, cost, qf, count, residual, kind) instead of a table",
    )
    p.add_argument(
        "--plot",
        metavar="PNG",
        default=None,
        help="also draw the lowest-cost motion (robot snapshots) to this PNG file",
    )
    p.set_defaults(run=_run_solve)

    p = sub.add_parser(
        "sweep",
        help="solve Example 1 over a range of beta",
        description="Solve Example 1 at each beta of START:STOP:STEP (degrees, STOP included "
        "when it lands on the grid), one compiled solver for all, and write one CSV row per "
        "beta and solution (and a JSON file next to the CSV).",
    )
    p.add_argument(
        "--beta",
        type=_range,
        required=True,
        metavar="START:STOP:STEP",
        help="the beta values in degrees, e.g. -180:180:15",
    )
    common(p, 64, "fresh random anchors per beta (default 64)")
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
    p.set_defaults(run=_run_sweep)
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
        if argv[i - 1] in ("--beta",) and argv[i][:1] == "-" and argv[i][1:2].isdigit():
            argv[i - 1 : i + 1] = [f"{argv[i - 1]}={argv[i]}"]
    try:
        ns = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version and argument errors
        return e.code if isinstance(e.code, int) else 0
    stop = _Interrupts()
    try:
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


if __name__ == "__main__":
    raise SystemExit(main())
