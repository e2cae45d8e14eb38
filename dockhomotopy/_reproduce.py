"""The paper's Examples 1-3 solved again and set beside what the paper prints: the
computation behind `dockhomotopy reproduce`, returned as a `ReproduceReport`."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import jax
import numpy as np

from . import _paper
from ._analysis import alpha_turns
from ._examples import example1, example1_args, example2, example3
from ._homotopy._memory import check_fits
from ._ocp._rank import TerminalRank
from ._ocp._trivial import TrivialDockingProblem
from ._schema import FINAL_TIME, metadata
from ._solve import BOUNDED_OPTIONS, SolveReport, anchors_meta, solve, solve_anchors

DEFAULT_ANCHORS = 200
QUICK_ANCHORS = 32
STAGES = 6


def check_solve_fits(num_anchors: int, problem, record: int = 0, what: str | None = None) -> None:
    """Raises a one-line `ValueError` before any work when `solve` on `num_anchors` anchors
    of `problem` (recording `record` points per path) would not fit in memory.

    Besides the tracker's results, `solve` keeps about 6 N + 10 numbers per anchor."""
    n = problem.num_unknowns
    what = f"--anchors {num_anchors}: a run" if what is None else what
    check_fits(num_anchors, n, record, extra_per_lane=8 * (6 * n + 10), what=what)


def timed_solve(
    label: str, problem, args, num_anchors: int, key, log=None, meta=None, **solve_kwargs
):
    """`solve` from the anchors `solve_anchors` draws, timed, with a line to `log` before
    and after; the report's metadata block gets the box they came from, the `label` as
    its `problem`, and `meta`. **Returns:** `(report, anchors, seconds)`."""
    log = log or (lambda message: None)
    log(
        f"  {label}: tracking {num_anchors} anchors ({problem.num_unknowns} unknowns; "
        "the first run of a problem compiles its solver) ..."
    )
    start = time.perf_counter()
    anchors = solve_anchors(problem, args, num_anchors, key, **solve_kwargs)
    drawn = {k: v for k, v in solve_kwargs.items() if k != "progress"}
    meta = {"problem": label, **anchors_meta(problem, args, **drawn), **(meta or {})}
    report = solve(problem, args, anchors=anchors, meta=meta, **solve_kwargs)
    seconds = time.perf_counter() - start
    best = report.best
    found = f"best t_f = {best.t_f:.6f} s, cost {best.cost:.6g}" if best else "no solution"
    log(
        f"  {label}: {report.reached}/{report.anchors} reached a solution, "
        f"{len(report.solutions)} distinct; {found} ({seconds:.1f} s)"
    )
    return report, anchors, seconds


def animation_filename(figure_filename: str) -> str:
    """The animation that goes with a case's figure: `fig3_example1_beta45.png` ->
    `docking_example1_beta45.gif`."""
    return "docking_" + Path(figure_filename).stem.split("_", 1)[-1] + ".gif"


@dataclasses.dataclass
class ReproducedCase:
    """One of the paper's figures of an optimal motion, solved again.

    **Attributes:**

    - `paper`: what the paper prints about it (`_paper.PaperCase`).
    - `problem`, `args`: the problem solved.
    - `report`: the `SolveReport` (None until solved).
    - `anchors`: the anchors tracked, `(N, num_unknowns)`, unscaled.
    - `seconds`: how long the solve took (compilation included).
    """

    paper: _paper.PaperCase
    problem: Any
    args: Any
    report: SolveReport | None = None
    anchors: Any = None
    seconds: float = 0.0

    @property
    def animation_filename(self) -> str:
        """The file of this case's animation (`reproduce --animate`)."""
        return animation_filename(self.paper.filename)

    @property
    def matches_paper(self) -> bool:
        """Whether the best final time rounds to the caption's."""
        best = self.report.best
        return best is not None and _paper.matches_printed(best.t_f, self.paper.printed_tf)

    def to_dict(self) -> dict:
        return {
            "label": self.paper.label,
            "figure": self.paper.figure,
            "paper_t_f": self.paper.printed_tf,
            "matches_paper": self.matches_paper,
            "seconds": self.seconds,
            "figure_file": self.paper.filename,
            "report": self.report.to_dict(),
        }


def _fmt(x: float | None, digits: int = 3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


TABLE_HEADER = [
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


def _table_row(case: ReproducedCase) -> list[str]:
    report, best, printed = case.report, case.report.best, case.paper.printed_tf
    if best is None:
        match = "no solution"
    elif printed is None:
        match = "(none printed)"
    else:
        match = "yes" if case.matches_paper else "no"
    return [
        case.paper.label,
        str(case.paper.figure),
        _fmt(printed),
        _fmt(best.t_f if best else None, 6),
        _fmt(best.cost if best else None, 4),
        best.kind if best else "-",
        f"{report.reached}/{report.anchors}",
        str(report.at_bound) if report.homotopy == "bounded" else "-",
        str(len(report.solutions)),
        report.homotopy + (", scaled" if report.scaling is not None else ""),
        match,
    ]


@dataclasses.dataclass
class ReproduceReport:
    """What `reproduce` found, next to what the paper prints.

    **Attributes:**

    - `anchors`, `seed`, `quick`: the settings it ran with.
    - `seconds`: how long the computation took (figures are drawn by the caller).
    - `cases`: the four cases by key (`example1_beta45`, `example1_beta-135`, `example2`,
        `example3`), each a `ReproducedCase`.
    - `square_system`: Example 2 as the paper's square system: `(rank, points)` from
        `TrivialDockingProblem.final_time_curve` (None when Example 2 has no solution).
    - `square_seconds`: how long that took.
    - `zero_curve`: the summary of Example 3's zero curve drawn as Figure 7: its anchor
        index, result, the solution it reached (`solution`, 0 for the cheapest, with its
        `solution_t_f` and `solution_cost`), points, arc length, `alpha_turns`, the `s`,
        `alpha`, `t_f` samples, and of the whole batch `curves`, `turning_curves` (those
        that turn back in alpha at least once) and `max_alpha_turns`. The curve is the one
        that turns back most among the paths to the cheapest root, or, where none of those
        turns back, among the paths to any root.
    - `curve`: that recorded curve itself (a `Curve`).
    - `notes`: the paragraphs that explain the differences from the paper.
    """

    DEFAULT_ANCHORS: ClassVar[int] = DEFAULT_ANCHORS
    """Anchors per case of `reproduce()`."""
    QUICK_ANCHORS: ClassVar[int] = QUICK_ANCHORS
    """Anchors per case of `reproduce(quick=True)`."""
    STAGES: ClassVar[int] = STAGES
    """The stages of `dockhomotopy reproduce` that it logs, the figures last."""
    ZERO_CURVE_FIGURE: ClassVar[int] = _paper.ZERO_CURVE_FIGURE
    """The paper's figure number of Example 3's zero curve."""
    ZERO_CURVE_FILENAME: ClassVar[str] = _paper.ZERO_CURVE_FILENAME
    """The file of that figure."""

    anchors: int
    seed: int
    quick: bool
    seconds: float
    cases: dict[str, ReproducedCase]
    square_system: tuple[TerminalRank, list[dict]] | None
    square_seconds: float
    zero_curve: dict
    curve: Any
    notes: list[str]

    @staticmethod
    def filenames(animate: bool = False) -> list[str]:
        """The files `dockhomotopy reproduce --out DIR` writes in DIR: `results.json`,
        `results.md`, the figures of the four cases and of the zero curve, and with
        `animate` an animation of each case."""
        names = ["results.json", "results.md", *(c.filename for c in _paper.CASES)]
        names.append(_paper.ZERO_CURVE_FILENAME)
        if animate:
            names += [animation_filename(c.filename) for c in _paper.CASES]
        return names

    @property
    def header(self) -> str:
        """The one-line title of the printed and Markdown results."""
        quick = " (--quick)" if self.quick else ""
        return (
            f"dockhomotopy reproduce{quick}: {self.anchors} anchors per case, seed "
            f"{self.seed}, {self.seconds:.0f} s"
        )

    def table_rows(self) -> list[list[str]]:
        """The comparison table, one row of strings per case (columns `TABLE_HEADER`)."""
        return [_table_row(case) for case in self.cases.values()]

    def text(self, width: int = 100) -> str:
        """The header, the comparison table and the notes, as plain text."""
        import textwrap

        rows = self.table_rows()
        widths = [max(len(r[i]) for r in [TABLE_HEADER] + rows) for i in range(len(TABLE_HEADER))]

        def line(r):
            cells = zip(r, widths)
            return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(cells))

        table = [line(TABLE_HEADER), line(["-" * w for w in widths])] + [line(r) for r in rows]
        out = [self.header, "\n".join(table), ""]
        for note in self.notes:
            out += [textwrap.fill(note, width), ""]
        return "\n".join(out)

    def markdown(self, figures: list[str] = ()) -> str:
        """The header, table and notes as Markdown, with the `figures` (file names) shown."""
        md = [f"# {self.header}", ""]
        md += ["| " + " | ".join(TABLE_HEADER) + " |", "|" + "---|" * len(TABLE_HEADER)]
        md += ["| " + " | ".join(r) + " |" for r in self.table_rows()]
        md += [""] + [note + "\n" for note in self.notes]
        md += ["## Figures", ""] + [f"![{name.rsplit('.', 1)[0]}]({name})" for name in figures]
        return "\n".join(md + [""])

    def to_dict(self) -> dict:
        """What `results.json` holds: the metadata block of the run (each case's report
        has its own, of its problem), the cases, Example 2's square system, Example 3's
        zero curve and the notes, in the output schema (`docs/schema.json`)."""
        square = None
        if self.square_system is not None:
            rank, points = self.square_system
            square = {
                "rank": rank.rank,
                "num_conditions": rank.num_conditions,
                "singular_values": np.asarray(rank.singular_values).tolist(),
                "independent": list(rank.independent),
                "dependent": list(rank.dependent),
                "curve": points,
                "seconds": self.square_seconds,
            }
        meta = metadata(command="reproduce", seed=self.seed, anchors=self.anchors)
        meta["quick"] = bool(self.quick)
        return {
            "meta": meta,
            "seconds": self.seconds,
            "cases": {k: c.to_dict() for k, c in self.cases.items()},
            "example2_square_system": square,
            "zero_curve_example3": self.zero_curve | {"figure_file": _paper.ZERO_CURVE_FILENAME},
            "notes": self.notes,
        }


def _pick_zero_curve(report: SolveReport):
    # Figure 7's curve: of the paths to the cheapest root, the one whose alpha turns back
    # most often (the longest on ties). Where none of them turns back but a path to another
    # root does, that root's most turning path instead: the figure is there to show a curve
    # that continuation in alpha could not follow. Failing any solution, the longest curve.
    # **Returns:** `(index, curve, turns)`, `turns` the count of every path, `(N,)`.
    curves = report.track.curve
    count = np.asarray(curves.count)
    alpha = np.asarray(curves.alpha)
    arclength = np.asarray(report.track.stats["arclength"])
    turns = np.array([alpha_turns(alpha[i, : count[i]]) for i in range(count.size)], int)
    if report.solutions:
        best = np.asarray(report.solutions[0].anchors)
        reached = np.concatenate([np.asarray(s.anchors) for s in report.solutions])
        candidates = best if turns[best].max() > 0 or turns[reached].max() == 0 else reached
    else:
        candidates = np.arange(count.size)
    index = int(max(candidates, key=lambda i: (turns[i], arclength[i], i)))
    return index, jax.tree_util.tree_map(lambda x: x[index], curves), turns


def _zero_curve_summary(case: ReproducedCase, index: int, curve, turns) -> dict:
    count = int(curve.count)
    alpha = np.asarray(curve.alpha)[:count]
    solutions = case.report.solutions
    # Which solution (0: the cheapest) the path reached, if any.
    reached = [k for k, s in enumerate(solutions) if index in np.asarray(s.anchors)]
    solution = reached[0] if reached else None
    return {
        "anchor_index": index,
        "anchor": np.asarray(case.anchors[index]).tolist(),
        "result": str(case.report.track.result_names()[index]),
        # The curve was picked among the paths to a solution whenever there is one.
        "reached": case.report.best is not None,
        "solution": solution,
        "solution_t_f": None if solution is None else float(solutions[solution].t_f),
        "solution_cost": None if solution is None else float(solutions[solution].cost),
        "points": count,
        "arclength": float(np.asarray(case.report.track.stats["arclength"])[index]),
        "alpha_turns": int(turns[index]),
        # Every path's curve of the batch: how many turn back in alpha, and at most how often.
        "curves": int(turns.size),
        "turning_curves": int(np.count_nonzero(turns)),
        "max_alpha_turns": int(turns.max()),
        "s": np.asarray(curve.s)[:count].tolist(),
        "alpha": alpha.tolist(),
        FINAL_TIME: np.asarray(curve.w)[:count, -1].tolist(),
    }


def _example1_note(cases) -> list[str]:
    report45 = cases["example1_beta45"].report
    b45, b135 = report45.best, cases["example1_beta-135"].report.best
    if b45 is None or b135 is None:
        return []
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
    return [_paper.EXAMPLE1_NOTE.format(tf45=f"{b45.t_f:.4f}", tf135=f"{b135.t_f:.4f}", near=near)]


def _example2_note(cases, square) -> list[str]:
    best2 = cases["example2"].report.best
    if best2 is None or square is None:
        return []
    rank, points = square
    if len(points) > 1:
        low = min(points, key=lambda p: p["cost"])
        paper = [p for p in points if p["t_f"] == _paper.EXAMPLE2.printed_tf]
        curve = (
            f"Following the square system's solution curve through our root in t_f "
            f"(Levenberg-Marquardt at each fixed t_f), all six conditions hold to "
            f"1e-10 from t_f = {points[0]['t_f']:.3f} s to {points[-1]['t_f']:.3f} s, "
            f"and the cost along it is lowest, {low['cost']:.4f}, at t_f = "
            f"{low['t_f']:.3f} s."
        )
        if paper:
            curve += (
                f" At the paper's {_paper.EXAMPLE2.printed_tf} s the square system "
                f"is solved too, at cost {paper[0]['cost']:.4f}: the paper's "
                "'trivial' solve returned one point of this curve, not its optimum."
            )
    else:
        curve = "The square system could not be followed away from our root."
    return [
        _paper.EXAMPLE2_NOTE.format(
            rank=rank.rank,
            num=rank.num_conditions,
            smin=float(np.min(rank.singular_values)),
            dependent=", ".join(rank.dependent) or "none",
            tf=f"{best2.t_f:.4f}",
            cost=f"{best2.cost:.4f}",
            curve=curve,
        )
    ]


def _example3_note(case: ReproducedCase, zero: dict) -> str:
    if zero["reached"]:
        if zero["solution"] == 0:
            root = "the cheapest root"
        else:
            root = (
                f"a root at t_f = {zero['solution_t_f']:.4f} s (cost {zero['solution_cost']:.2f}; "
                "no curve to the cheapest root turns back in alpha)"
            )
        turns = zero["alpha_turns"]
        shape = (
            f"alpha turns back {turns} times on the way to alpha = 1, so continuation in "
            "alpha alone could not follow it"
            if turns
            else "alpha rises monotonically along it"
        )
        curve = (
            f"Fig. 7 plots alpha against arc length along the zero curve from anchor "
            f"#{zero['anchor_index']} to {root}: {shape}. Of the {zero['curves']} curves "
            f"tracked, {zero['turning_curves']} turn back in alpha at least once (at most "
            f"{zero['max_alpha_turns']} times)."
        )
    else:
        curve = (
            f"No anchor reached a solution ({case.report.anchors} tried; more --anchors "
            f"help), so Fig. 7 shows the longest curve tracked, which ends with "
            f"{zero['result']}."
        )
    return _paper.EXAMPLE3_NOTE.format(n=case.problem.num_unknowns, curve=curve)


# The example number and beta (degrees, Example 1 only) of each case, for its metadata.
_EXAMPLES = {
    _paper.EXAMPLE1_BETA45.key: (1, 45.0),
    _paper.EXAMPLE1_BETA_M135.key: (1, -135.0),
    _paper.EXAMPLE2.key: (2, None),
    _paper.EXAMPLE3.key: (3, None),
}


def _cases() -> dict[str, ReproducedCase]:
    problem1, args45 = example1(45.0)
    problem2, args2 = example2()
    problem3, args3 = example3()
    cases = (
        ReproducedCase(_paper.EXAMPLE1_BETA45, problem1, args45),
        ReproducedCase(_paper.EXAMPLE1_BETA_M135, problem1, example1_args(-135.0)),
        ReproducedCase(_paper.EXAMPLE2, problem2, args2),
        ReproducedCase(_paper.EXAMPLE3, problem3, args3),
    )
    return {c.paper.key: c for c in cases}


def reproduce(
    num_anchors: int | None = None,
    *,
    seed: int = 0,
    quick: bool = False,
    log: Callable[[str], None] | None = None,
    progress: bool = False,
) -> ReproduceReport:
    """Solves the paper's Examples 1 (beta = 45 and -135 deg), 2 and 3 from many random
    anchors, follows Example 2's square system along its curve of solutions, and picks
    Example 3's zero curve for Figure 7.

    **Arguments:**

    - `num_anchors`: anchors per case; default 200, or 32 with `quick`.
    - `seed`: the seed of the anchors (case i draws with `fold_in(PRNGKey(seed), i)`).
    - `quick`: a smoke test (fewer anchors by default); the answers may miss solutions.
    - `log`: called with a line of progress at each stage (default: silent).
    - `progress`: also show a bar of the paths finished in each case (as for `solve`).

    **Returns:**

    A [`dockhomotopy.ReproduceReport`][]. Raises a one-line `ValueError` before any work
    when the batches would not fit in memory.
    """
    log = log or (lambda message: None)
    num = num_anchors if num_anchors is not None else (QUICK_ANCHORS if quick else DEFAULT_ANCHORS)
    if not (isinstance(num, int) and num >= 1):
        raise ValueError(f"num_anchors must be an integer >= 1, got {num!r}")
    key = jax.random.PRNGKey(seed)
    started = time.perf_counter()
    cases = _cases()
    # Example 3's paths are recorded (the whole step budget fits) to draw Figure 7 from the
    # same batch, rather than compiling a second, single-path tracker.
    record = dataclasses.replace(BOUNDED_OPTIONS, record=BOUNDED_OPTIONS.max_steps)
    for case in cases.values():
        check_solve_fits(num, case.problem, record.record if case.paper is _paper.EXAMPLE3 else 0)
    log(f"dockhomotopy reproduce: {num} anchors per case, seed {seed}")
    for stage, case in enumerate(cases.values(), start=1):
        log(f"[{stage}/{STAGES}] {case.paper.label}")
        kwargs = {"solver": record} if case.paper is _paper.EXAMPLE3 else {}
        example, beta = _EXAMPLES[case.paper.key]
        meta = {"command": "reproduce", "example": example, "beta_deg": beta, "seed": seed}
        case.report, case.anchors, case.seconds = timed_solve(
            case.paper.label,
            case.problem,
            case.args,
            num,
            jax.random.fold_in(key, stage),
            log,
            meta,
            progress=progress,
            **kwargs,
        )

    log(f"[5/{STAGES}] Example 2 as the paper's square system: rank, solution curve")
    start = time.perf_counter()
    square = None
    best2 = cases["example2"].report.best
    if best2 is not None:
        full, _ = example2(independent=False)
        root = cases["example2"].problem.split(best2.w)
        through = (_paper.EXAMPLE2.printed_tf,)
        square = TrivialDockingProblem(full).final_time_curve(
            root.qdot0, root.t_f, cases["example2"].args, through=through
        )
    square_seconds = time.perf_counter() - start
    log(f"  done ({square_seconds:.1f} s)")

    ex3 = cases["example3"]
    index, curve, turns = _pick_zero_curve(ex3.report)
    zero = _zero_curve_summary(ex3, index, curve, turns)
    notes = _example1_note(cases) + _example2_note(cases, square)
    notes += [_example3_note(ex3, zero), _paper.SEARCH_NOTE, _paper.PROBLEM2_NOTE]
    seconds = time.perf_counter() - started
    return ReproduceReport(
        num, seed, quick, seconds, cases, square, square_seconds, zero, curve, notes
    )
