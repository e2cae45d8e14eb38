"""Sweeps: `solve` at each value of a parameter carried in `args`, one compiled solver for
all, written as it goes and resumable."""

from __future__ import annotations

import csv
import dataclasses
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PyTree

from . import _schema
from ._analysis import RESIDUAL_TOL
from ._cache import setup as _setup_compile_cache
from ._distributed import UNIT_SIZE, Program, as_executor, track_jobs
from ._distributed import _stride as _check_unit_size
from ._files import check_writable, json_text, write_text
from ._problem import as_problem
from ._progress import CompileFirstBar
from ._solve import SolveReport, _report, _setup, anchors_meta, solve, solve_anchors


@dataclasses.dataclass
class SweepTable:
    """One row per (parameter value, solution), plus one summary per parameter value.

    **Attributes:**

    - `parameter`: the swept parameter's name.
    - `rows`: dicts with the parameter value, `rank` (0 = lowest cost), `t_f`, `cost`,
        `count`, `kind`, `residual`, and `q_f` (a list, named by the metadata's
        `coordinate_names`): the output schema's sweep row (`docs/schema.json`).
    - `summaries`: per value: `anchors`, `reached`, `results`, and `solutions_w`, the
        unknowns of each solution (what a resumed continuation sweep starts from).
    - `reports`: the `SolveReport` of each value tracked in this call (values read back
        by a resumed sweep have none).
    - `meta`: the output schema's metadata block (`sweep` fills it), with the sweep's
        `parameter`, `values` and `settings` (what a resumed sweep must match).
    """

    parameter: str
    rows: list[dict]
    summaries: list[dict]
    reports: list[SolveReport]
    meta: dict = dataclasses.field(default_factory=dict)

    def best(self) -> list[dict]:
        """The lowest-cost row of each parameter value."""
        return [r for r in self.rows if r["rank"] == 0]

    def summary(self) -> str:
        """A plain-text table, one line per value: how many anchors reached a solution,
        how many distinct solutions, and the lowest-cost one, its columns named as in the
        output schema."""
        units = self.meta.get("units") or {}
        parameter = self.parameter
        t_f = _schema.column(_schema.FINAL_TIME, units.get(_schema.FINAL_TIME))
        lines = [
            f"{_schema.column(parameter, units.get(parameter)):>10} {'reached':>9} "
            f"{'distinct':>8} {t_f:>10} {'cost':>12}  kind"
        ]
        best = {row[parameter]: row for row in self.best()}
        for summary in self.summaries:
            value = summary[parameter]
            distinct = sum(1 for row in self.rows if row[parameter] == value)
            row = best.get(value)
            found = (
                f"{row['t_f']:>10.6f} {row['cost']:>12.6g}  {row['kind']}" if row else "no solution"
            )
            reached = f"{summary['reached']:>4}/{summary['anchors']:<4}"
            lines.append(f"{value:>10g} {reached} {distinct:>8} {found}")
        return "\n".join(lines)

    def csv_text(self) -> str:
        """The rows as CSV text: one column per name of the schema's sweep row, with its
        unit (`t_f [s]`), and `q_f` in one column per coordinate (`q_f[x0] [m]`, ...).
        The metadata block is the JSON's (`to_json`), written next to the CSV."""
        header = _schema.csv_header(self.parameter, self.meta, self.rows)
        buffer = io.StringIO(newline="")
        writer = csv.DictWriter(buffer, fieldnames=header)
        writer.writeheader()
        writer.writerows(
            dict(zip(header, _schema.csv_values(row, self.parameter))) for row in self.rows
        )
        return buffer.getvalue()

    def to_csv(self, path) -> Path:
        """Writes the rows to `path` as CSV, atomically (an interrupted write leaves the
        old file). **Returns:** the path."""
        return write_text(path, self.csv_text())

    def to_json(self, path=None) -> str:
        """The table (meta, parameter, rows, summaries) as JSON text, also written to
        `path` atomically when given."""
        text = json_text(
            {
                "meta": self.meta,
                "parameter": self.parameter,
                "rows": self.rows,
                "summaries": self.summaries,
            }
        )
        if path is not None:
            write_text(path, text)
        return text

    @classmethod
    def from_json(cls, path) -> SweepTable:
        """A table written by `to_json` (without `reports`); rows written with the names of
        schema 1 (`tf`, `qf_0`, ...) are read in this schema's. Raises a one-line
        `ValueError` for a file that is not one."""
        try:
            payload = json.loads(Path(path).read_text())
            table = cls(
                parameter=payload["parameter"],
                rows=[_schema.upgrade_row(row) for row in payload["rows"]],
                summaries=list(payload["summaries"]),
                reports=[],
                meta=dict(payload.get("meta", {})),
            )
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise ValueError(f"{path}: not a sweep table written by dockhomotopy ({e})") from None
        return table


def _settings(parameter, values, num_anchors, key, continuation, solve_kwargs, meta):
    # What a resumed sweep must share with the one it resumes (JSON-comparable).
    from . import __version__

    def describe(v):
        if callable(v) and not isinstance(v, eqx.Module):
            return getattr(v, "__qualname__", type(v).__name__)
        return repr(v)

    return {
        "version": __version__,
        "parameter": parameter,
        "values": [float(v) for v in values],
        "num_anchors": int(num_anchors),
        "key": np.asarray(jax.random.key_data(key)).ravel().tolist(),
        "continuation": bool(continuation),
        "solve_kwargs": {k: describe(v) for k, v in sorted(solve_kwargs.items())},
        "meta": json.loads(json_text(meta or {})),
    }


def _resumed(json_path: Path, settings: dict) -> SweepTable:
    table = SweepTable.from_json(json_path)
    old = table.meta.get("settings")
    if old != settings:
        differ = sorted(
            k for k in set(settings) | set(old or {}) if (old or {}).get(k) != settings.get(k)
        )
        raise ValueError(
            f"--resume: {json_path} holds a sweep run with other settings (they differ in "
            f"{', '.join(differ)}); use another output or run without --resume"
        )
    return table


def sweep(
    problem,
    make_args: Callable[[float], PyTree],
    values: Sequence[float],
    *,
    parameter: str = "value",
    num_anchors: int = 128,
    key=None,
    continuation: bool = False,
    progress: bool = True,
    out=None,
    resume: bool = False,
    meta: dict | None = None,
    executor=None,
    unit_size: int = UNIT_SIZE,
    **solve_kwargs,
) -> SweepTable:
    """`solve` at each parameter value, with one compiled solver for the whole sweep.

    **Arguments:**

    - `problem`: as for `solve`.
    - `make_args`: `value -> args` (e.g. `example1_args` for beta in degrees); every value
        must give arrays of the same shapes, so nothing recompiles.
    - `values`: the parameter values.
    - `parameter`: the name of the parameter in the table.
    - `num_anchors`, `key`: fresh anchors per value (the same key is split per value).
    - `continuation`: also start from the previous value's solutions (natural-parameter
        continuation): they replace the first anchors of the next value's draw, so the
        batch shape, and the compiled program, stay the same.
    - `progress`: show a progress bar of the values (tqdm, on stderr or in the
        notebook). It says "compiling …" until the first value is solved, and times the
        work from there.
    - `out`: a CSV path. The table is written there (and as JSON next to it, `.json`)
        after every value, atomically, so an interrupted sweep keeps what it finished.
        Both paths are checked before the first value is solved.
    - `resume`: with `out`, read the JSON back and solve only the values it lacks. The
        sweep's settings (values, anchors, key, continuation, `solve_kwargs`, `meta`)
        must be those it was written with; the result is the one an uninterrupted sweep
        gives.
    - `meta`: more entries for the metadata block (e.g. the command and seed that ran
        it), recorded in the settings too.
    - `executor`: track on this `concurrent.futures.Executor` (e.g. `dh.ProcessPool(4)`)
        or `dask.distributed.Client`, in units of (one value, `unit_size` of its anchors).
        Without `continuation` the units of every value are in flight together; with it,
        those of one value at a time. Each value is written when its last unit is in, in
        the order of `values`; the table is the one a local sweep writes (bitwise for
        up to 128 anchors per value, beyond that to rounding: see `solve`), and `resume`
        works across the two.
    - `unit_size`: anchors per unit with an `executor`, rounded up to a multiple of 8,
        16 at least.
    - `solve_kwargs`: passed on to `solve`.

    **Returns:** a `SweepTable`.

    Raises a one-line `ValueError` for an output that cannot be written, or a `resume`
    from a file with other settings.
    """
    _setup_compile_cache()  # once per process, before the first compile: `use_compile_cache`
    executor = as_executor(executor)
    _check_unit_size(unit_size)
    key = jax.random.PRNGKey(0) if key is None else key
    values = list(values)
    settings = _settings(parameter, values, num_anchors, key, continuation, solve_kwargs, meta)
    csv_path = json_path = None
    if out is not None:
        csv_path = check_writable(out, "sweep output")
        json_path = check_writable(csv_path.with_suffix(".json"), "sweep output")
    elif resume:
        raise ValueError("sweep: `resume` needs `out`, the file to resume")
    block = _metadata(problem, make_args, values, parameter, num_anchors, solve_kwargs, meta)
    if resume and json_path.exists():
        table = _resumed(json_path, settings)
        table.meta = block | {"settings": settings}
    else:
        table = SweepTable(parameter, [], [], [], block | {"settings": settings})
    rows, summaries, reports = table.rows, table.summaries, table.reports
    finished = {s[parameter] for s in summaries}
    previous = [np.asarray(w) for w in summaries[-1]["solutions_w"]] if summaries else []
    done = sum(1 for v in values if float(v) in finished)
    bar = CompileFirstBar(
        len(values), f"sweep over {parameter}", "value", done, disable=not progress
    )
    position = {}
    for i, value in enumerate(values):
        position.setdefault(float(value), i)
    tracked = {}  # the reports of this call, by their value's position

    def record(value, report):
        nonlocal done
        tracked[position[float(value)]] = report
        reports[:] = [tracked[i] for i in sorted(tracked)]
        summaries.append(
            {
                parameter: float(value),
                "anchors": report.anchors,
                "reached": report.reached,
                "results": report.results,
                "solutions_w": [np.asarray(s.w).tolist() for s in report.solutions],
            }
        )
        for rank, s in enumerate(report.solutions):
            rows.append(_schema.sweep_row(parameter, value, rank, s))
        # Values finished out of order (on an executor) take their place in `values`.
        summaries.sort(key=lambda s: position[s[parameter]])
        rows.sort(key=lambda r: position[r[parameter]])
        if csv_path is not None:
            # JSON last: it is what a resumed sweep reads, so it never runs ahead of the CSV.
            table.to_csv(csv_path)
            table.to_json(json_path)
        done += 1
        if report.best is not None:
            bar.set_postfix(t_f=f"{report.best.t_f:.4f}", found=len(report.solutions))
        bar.update(done)  # the first update starts the clock: the compile is not timed

    if executor is not None and not continuation:
        # Every value's units in flight together; each value recorded as its last arrives.
        todo = ((i, v) for i, v in enumerate(values) if float(v) not in finished)
        jobs = ((v, make_args(v), jax.random.fold_in(key, i)) for i, v in todo)
        solved = _solved_on(
            executor, problem, jobs, num_anchors, unit_size, _report_meta(block), solve_kwargs
        )
        for value, report in bar.closing(solved):
            record(value, report)
        return table
    for i, value in enumerate(bar.closing(values)):
        if float(value) in finished:
            continue
        args = make_args(value)
        anchors = solve_anchors(
            problem, args, num_anchors, jax.random.fold_in(key, i), **solve_kwargs
        )
        if continuation and previous:
            seeds = np.stack(previous)[:num_anchors]
            anchors = anchors.at[: seeds.shape[0]].set(jnp.asarray(seeds))
        kwargs = {k: v for k, v in solve_kwargs.items() if k != "anchor_box"}
        if executor is not None:
            kwargs.update(executor=executor, unit_size=unit_size)
        report = solve(problem, args, anchors=anchors, meta=_report_meta(block), **kwargs)
        previous = [s.w for s in report.solutions]
        record(value, report)
    return table


def _metadata(problem, make_args, values, parameter, num_anchors, solve_kwargs, meta) -> dict:
    # The sweep's metadata block, before any work: what every value's solve shares.
    problem = as_problem(problem)
    drawn = anchors_meta(problem, make_args(values[0]), **solve_kwargs) if values else {}
    block = _schema.problem_metadata(problem, anchors=num_anchors, **drawn)
    block = _schema.merge(block, meta)
    block["parameter"] = parameter
    block["values"] = [float(v) for v in values]
    return block


def _report_meta(block: dict) -> dict:
    # What each value's report takes from the sweep's block: the caller's entries and the
    # box its anchors come from.
    return {k: block[k] for k in ("command", "problem", "example", "seed", "anchor_box")}


def _solved_on(executor, problem, jobs, num_anchors, unit_size, meta, solve_kwargs):
    # `(value, SolveReport)` of each job `(value, args, key)`, the report `solve` gives for
    # the anchors `sweep` draws, tracked on `executor` with every value's units in flight.
    kw = dict(solve_kwargs)
    residual_tol = kw.pop("residual_tol", RESIDUAL_TOL)
    classify = kw.pop("classify", True)
    width = kw.pop("width", 64)
    if kw.pop("devices", None) is not None:
        raise ValueError("sweep: `devices` is for a local run; give it or `executor`, not both")
    setup = {k: kw.pop(k, None) for k in ("solver", "options", "bounds")}
    setup["homotopy"] = kw.pop("homotopy", "auto")
    setup["scaling"] = kw.pop("scaling", "auto")
    anchor_box = kw.pop("anchor_box", None)
    if kw:
        raise TypeError(f"sweep: unexpected arguments for solve: {', '.join(sorted(kw))}")
    plans = {}
    programs = []

    def prepared():
        for job, (value, args, key) in enumerate(jobs):
            anchors = solve_anchors(problem, args, num_anchors, key, anchor_box=anchor_box, **setup)
            prob, plan, solver, per_call, scaled = _setup(
                problem, args, None, None, None, anchors, **setup
            )
            if not programs:
                programs.append(
                    Program(
                        prob,
                        setup["homotopy"],
                        setup["scaling"],
                        setup["bounds"],
                        solver,
                        per_call,
                        width,
                    )  # fmt: skip
                )
            plans[job] = (value, prob, args, plan)
            yield job, args, scaled

    # The program is made with the first job, before any unit is sent.
    todo = prepared()
    head = next(todo, None)
    if head is None:
        return
    for job, r in track_jobs(executor, programs[0], _chain(head, todo), unit_size):
        value, prob, args, plan = plans.pop(job)
        yield value, _report(prob, args, plan, r, residual_tol, classify, None, meta)


def _chain(head, rest):
    yield head
    yield from rest
