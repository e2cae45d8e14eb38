"""The experiment people run: many anchors on one problem (`solve`), every root verified by a
fresh evaluation. Built only on the public tracker and problem APIs."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import PyTree

from ._analysis import RESIDUAL_TOL, Solution, distinct_roots, relate, residual_text
from ._cache import setup as _setup_compile_cache
from ._distributed import UNIT_SIZE, Program, as_executor, track_on
from ._files import json_text
from ._homotopy._batch import track_batch
from ._homotopy._deprecated import warn_once
from ._homotopy._endgame import polish
from ._homotopy._iterate import PER_CALL_OPTIONS, AbstractTracker
from ._homotopy._lanes import on_blocks, pad_lanes
from ._homotopy._linalg import AutoLinearSolver
from ._homotopy._maps import FixedPointHomotopy
from ._homotopy._normal_flow import NormalFlow
from ._homotopy._region import BoundedHomotopy, Region
from ._homotopy._results import RESULTS, TrackResult
from ._homotopy._stored import stored_jit
from ._ocp._bounds import Bounds
from ._ocp._problem import DockingProblem
from ._ocp._scaling import Scaling
from ._ocp._second_order import second_order_kind
from ._problem import AbstractProblem, as_problem
from ._progress import check_progress, path_progress
from ._schema import FINAL_TIME, anchor_box_record, column, merge, problem_metadata


@dataclasses.dataclass
class SolveReport:
    """What `solve` found.

    **Attributes:**

    - `anchors`: how many anchors were tracked.
    - `reached`: how many paths ended at a verified solution (alpha = 1, a fresh residual
        within tolerance, `problem.admissible`: t_f > 0 for a docking problem).
    - `results`: count per outcome: the tracker's `RESULTS` codes, with two more:
        "unverified" (the tracker reported success but the fresh residual failed) and
        "nonphysical" (a root the problem does not admit, e.g. t_f <= 0). Counts add up to
        `anchors`.
    - `solutions`: the distinct solutions, sorted by cost.
    - `track`: the raw batched `TrackResult` (its `value` in the units of the unscaled problem).
    - `homotopy`: which map was tracked: "fixed-point" (the paper's eq. 24) or "bounded"
        (`BoundedHomotopy` on the problem's `Bounds`).
    - `scaling`: the `Scaling` the tracker worked in (None: unscaled).
    - `bounds`: the `Bounds` of the bounded homotopy (None for "fixed-point").
    - `at_bound`: how many paths ended at a verified zero of the bounded map in the shell
        around the bounds (a bound active, no root of F on that curve): counted apart from
        `reached`, never as solutions.
    - `meta`: the metadata block of the output schema (package version, problem, anchors,
        anchor box, homotopy, names and units of the unknowns and coordinates, and what
        the caller's `meta=` added: command, example, seed, ...).
    """

    anchors: int
    reached: int
    results: dict[str, int]
    solutions: list[Solution]
    track: TrackResult
    homotopy: str = "fixed-point"
    scaling: Scaling | None = None
    bounds: Bounds | None = None
    at_bound: int = 0
    meta: dict = dataclasses.field(default_factory=dict)

    @property
    def best(self) -> Solution | None:
        """The lowest-cost solution (None if no path reached one)."""
        return self.solutions[0] if self.solutions else None

    @property
    def success_rate(self) -> float:
        return self.reached / max(self.anchors, 1)

    def to_dict(self) -> dict[str, Any]:
        """The report in the output schema (`docs/schema.json`): `meta`, then the counts
        and the solution records."""
        out = {
            "meta": dict(self.meta),
            "homotopy": self.homotopy,
            "scaled": self.scaling is not None,
            "anchors": self.anchors,
            "reached": self.reached,
            "at_bound": self.at_bound,
            "results": dict(self.results),
            "solutions": [s.to_dict() for s in self.solutions],
        }
        if self.scaling is not None and np.isfinite(self.scaling.time):
            out["scales"] = {
                "length": self.scaling.length,
                "speed": self.scaling.speed,
                "time": self.scaling.time,
                "cost": self.scaling.cost,
            }
        if self.bounds is not None and self.scaling is not None:
            out["horizon"] = list(self.bounds.horizon(self.scaling))
        return out

    def to_json(self) -> str:
        return json_text(self.to_dict())

    def summary(self) -> str:
        """A short plain-text table of the solutions, its columns named as in the output
        schema."""
        t_f = column(FINAL_TIME, self.meta.get("units", {}).get(FINAL_TIME))
        lines = [
            f"{self.reached}/{self.anchors} anchors reached a verified solution "
            f"({self.homotopy} homotopy{', scaled' if self.scaling is not None else ''}); "
            + ", ".join(f"{k}: {v}" for k, v in self.results.items() if v),
            f"{'#':>3} {t_f:>10} {'cost':>12} {'count':>6} {'residual':>10}  kind",
        ]
        for i, s in enumerate(self.solutions):
            rel = ", ".join(f"{r} of #{j}" for j, r in s.related)
            lines.append(
                f"{i:>3} {s.t_f:>10.6f} {s.cost:>12.6f} {s.count:>6d} "
                f"{residual_text(s.residual):>10}  {s.kind}" + (f" ({rel})" if rel else "")
            )
        return "\n".join(lines)


def draw_anchors(problem, num_anchors: int, key, anchor_box=None) -> jax.Array:
    """Anchors uniform in a box.

    **Arguments:**

    - `problem`: gives `num_unknowns` and `default_anchor_box()`.
    - `num_anchors`: N.
    - `key`: a `jax.random` key (the draw is deterministic for a given key).
    - `anchor_box`: `(low, high)` arrays of shape `(num_unknowns,)`, or a function
        `(key, num_anchors) -> (N, num_unknowns)` array; default the problem's box.

    **Returns:** `Float[Array, "N num_unknowns"]`.
    """
    if callable(anchor_box):
        return jnp.asarray(anchor_box(key, num_anchors), jnp.float64)
    low, high = problem.default_anchor_box() if anchor_box is None else anchor_box
    # On the host: a box is a few numbers, and each eager JAX operation is a program to
    # fetch in a fresh process. One program draws.
    low = np.broadcast_to(np.asarray(low, np.float64), (problem.num_unknowns,))
    high = np.broadcast_to(np.asarray(high, np.float64), (problem.num_unknowns,))
    if not np.all(high > low):
        raise ValueError(f"anchor_box: need high > low everywhere, got {low} and {high}")
    return _uniform(key, low, high, (num_anchors, problem.num_unknowns))


@stored_jit
def _uniform(key, low, high, shape: tuple[int, int]) -> jax.Array:
    return jax.random.uniform(key, shape, jnp.float64, low, high)


class _Verdict(eqx.Module):
    # What a fresh evaluation says of each end point, through the AbstractProblem interface.
    residual: jax.Array
    cost: jax.Array
    t_f: jax.Array
    q_f: jax.Array
    admissible: jax.Array


@stored_jit
def _verify(problem: AbstractProblem, ws, args) -> tuple[jax.Array, _Verdict]:
    def one(w):
        return _Verdict(
            problem.residual(w, args),
            problem.cost(w, args),
            problem.final_time(w, args),
            problem.configuration(w, args),
            problem.admissible(w, args),
        )

    # In the tracker's blocks of lanes: a root's numbers do not depend on its batch.
    verdict = on_blocks(one, ws)
    return jnp.linalg.norm(verdict.residual, axis=1), verdict


@stored_jit
def _reduced_hessians(problem: AbstractProblem, ws, args):
    return jax.vmap(problem.reduced_hessian, in_axes=(0, None))(ws, args)


def _hessians_of(problem: AbstractProblem, ws, args):
    # The reduced Hessians at the rows of ws, computed on a multiple of `LANES` rows (copies
    # of the last fill the rest): one program for up to 8 distinct roots, whatever their
    # number in this call (a sweep's betas differ in it).
    num = ws.shape[0]
    # Padded on the host, as the rows are few: no eager programs.
    out = _reduced_hessians(problem, pad_lanes(np.asarray(ws), num), args)
    return None if out is None else np.asarray(out)[:num]


def _distinct_solutions(ws, verified, norms, verdict) -> list[Solution]:
    # One Solution per group of verified roots that agree, represented by its most accurate
    # member, sorted by cost.
    index = np.flatnonzero(verified)
    t_f, cost, q_f = (np.asarray(x) for x in (verdict.t_f, verdict.cost, verdict.q_f))
    solutions = []
    for group in distinct_roots(ws[index]):
        members = index[group]
        rep = members[np.argmin(norms[members])]
        solutions.append(
            Solution(
                w=ws[rep],
                t_f=float(t_f[rep]),
                cost=float(cost[rep]),
                q_f=q_f[rep],
                residual=float(norms[rep]),
                count=int(members.size),
                anchors=members,
            )
        )
    solutions.sort(key=lambda s: s.cost)
    return solutions


def _classify(problem: AbstractProblem, solutions: list[Solution], args) -> None:
    # The problem's optional second-order test, one compiled batch for all solutions.
    if not solutions:
        return
    hessians = _hessians_of(problem, np.stack([s.w for s in solutions]), args)
    if hessians is None:
        return
    for s, h in zip(solutions, np.asarray(hessians)):
        s.kind = second_order_kind(h)


def solve(
    problem,
    args: PyTree,
    *,
    num_anchors: int = 256,
    key=None,
    anchor_box=None,
    anchors=None,
    solver: AbstractTracker | None = None,
    options: dict | None = None,
    residual_tol: float = RESIDUAL_TOL,
    classify: bool = True,
    width: int = 64,
    devices=None,
    threads: int | None = None,
    workers: int | None = None,
    homotopy: str = "auto",
    scaling: Scaling | bool | str | None = "auto",
    bounds: Bounds | None = None,
    meta: dict | None = None,
    progress: bool | Callable[[int, int], None] = False,
    executor=None,
    unit_size: int = UNIT_SIZE,
) -> SolveReport:
    """Tracks the homotopy from many random anchors and reports the solutions reached.

    **Arguments:**

    - `problem`: an [`dockhomotopy.AbstractProblem`][], e.g. a `DockingProblem`: its
        residual, anchor box, cost, final time, configuration and angles, physical
        admissibility and optional second-order test are all `solve` uses of it.
    - `args`: the problem's parameters.
    - `num_anchors`: how many anchors to draw (ignored when `anchors` is given).
    - `key`: `jax.random` key for the draw; default `PRNGKey(0)`, so results repeat.
    - `anchor_box`: see `draw_anchors`, in the unknowns' own units; default the problem's
        `scaled_anchor_box()` in scaled units when scaled, else its `default_anchor_box()`
        (for a `DockingProblem`: q̇(0) in [-1, 1] units, the multipliers in [-0.1, 0.1],
        t_f in [0.3, 1.75] time scales; unscaled, q̇(0) and multipliers in [-1, 1], t_f in
        [0.5, 3]).
    - `anchors`: an explicit `(N, num_unknowns)` array of anchors (unscaled units) instead
        of a draw.
    - `solver`: the tracker (e.g. `NormalFlow(...)`), as for `track_batch`. Default
        `NormalFlow()` for the fixed-point map, and `BOUNDED_OPTIONS` (tighter tolerances,
        two restarts, a larger step budget: bounded curves are long) for the bounded one.
    - `options`: per-call settings for `track_batch` ("max_steps", "record"). A tracker or
        a dict of its fields given here (the older spelling) is taken as `solver`, with a
        `DeprecationWarning`.
    - `homotopy`: "fixed-point" (the paper's eq. 24, exactly), "bounded"
        (`BoundedHomotopy` on `bounds`: curves stay bounded by construction, answers with
        a bound active get the code `at_bound`), or "auto": the problem's
        `default_homotopy` ("bounded" for Problem 2, "fixed-point" otherwise).
    - `scaling`: a `Scaling`, True (the problem's own `problem.scaling(args)`), False/None
        (track F itself), or "auto": the problem's `default_scaling` (scaled for Problem 2,
        unscaled otherwise). Roots are the same either way; the curves, and so which roots
        are reached, differ.
    - `bounds`: the `Bounds` of the bounded homotopy (default `Bounds()`).
    - `residual_tol`: the largest ||F(w)|| of a verified solution.
    - `classify`: run the second-order check on each distinct solution.
    - `width`, `devices`, `threads`: as for `track_batch` (batches spread over all
        devices; `threads=K` tracks K shares at once on each; by default one per CPU
        core where the problem's map makes no LAPACK call, with 256 anchors each at
        least; `threads=1` tracks on the calling thread alone).
    - `workers`: worker processes pinned one per core, as for `track_batch` (`workers=K`
        starts K; 0 uses none; by default they start once the process has spent 2 s in
        warm calls, and serve the calls after that).
    - `meta`: entries for the report's metadata block (`SolveReport.meta`), e.g. the
        command, example and seed that ran it, or the `anchor_box` explicit `anchors`
        were drawn from.
    - `progress`: True shows a bar of the paths finished (tqdm, on stderr or in the
        notebook); a function is called as `progress(finished, total)` instead. Either is
        driven from Python between the tracker's compiled calls and changes no result.
    - `executor`: track the anchors on this `concurrent.futures.Executor` (e.g.
        `dh.ProcessPool(4)`, or a `dask.distributed.Client`), `unit_size` anchors per task;
        the anchors are drawn, and the roots verified, here. The report is the one a
        local run gives: bitwise for batches of up to 128 anchors, beyond that to
        rounding (the tracker's first and last steps are compiled for the whole batch's
        size; see the "Distributed sweeps" page). `devices` must then be None (each
        worker uses its own), and `progress` shows nothing.
    - `unit_size`: anchors per task with an `executor`, rounded up to a multiple of 8,
        16 at least.

    Where `problem.for_tracking()` is another problem (for a `DockingProblem` with an
    adaptive `Shooting`: the same problem integrated at `Shooting.tracking_tol`), the curves
    are tracked on that one. Each answer, successful or at a bound, is then polished by
    Newton's method on `problem`'s own map (`dh.polish`, up to 6 steps, here in the calling
    process) and verified there. The report's `track` holds the polished points, codes
    and residuals, and its Jacobian counts include the polish's.

    **Returns:** a `SolveReport`. Every solution in it was verified by a fresh evaluation
    of the residual outside the tracker, and is admissible (`problem.admissible`: t_f > 0
    for a docking problem); a path that fails verification is counted as a failure, never
    as a solution.
    """
    _setup_compile_cache()  # once per process: see `use_compile_cache`
    executor = as_executor(executor)
    if executor is not None and devices is not None:
        raise ValueError("solve: `devices` is for a local run; give it or `executor`, not both")
    if executor is not None and threads is not None:
        raise ValueError("solve: `threads` is for a local run; give it or `executor`, not both")
    if executor is not None and workers is not None:
        raise ValueError("solve: `workers` is for a local run; give it or `executor`, not both")
    check_progress(progress)
    anchors_given = anchors is not None
    problem, plan, solver, per_call, anchors = _setup(
        problem, args, num_anchors, key, anchor_box, anchors, solver, options, homotopy, scaling,
        bounds,
    )  # fmt: skip
    box = None if anchors_given else _box_record(problem, plan, anchor_box)
    # The map tracked: the problem's own, or its cheaper `for_tracking()` (the same units
    # and region: they come from the problem's data, not from its integration).
    cheap = problem.for_tracking()
    tracked = plan if cheap is problem else _plan(cheap, args, homotopy, scaling, bounds)
    if executor is None:
        with path_progress(progress, int(anchors.shape[0])) as report_progress:
            r = _tracked(
                tracked, anchors, solver, per_call, width, devices, report_progress, threads,
                workers,
            )  # fmt: skip
    else:
        program = Program(cheap, homotopy, scaling, bounds, solver, per_call, width)
        r = track_on(executor, program, args, anchors, unit_size)
    if tracked is not plan:
        r = _polished(plan, r, anchors, solver)
    return _report(problem, args, plan, r, residual_tol, classify, box, meta)


def _setup(
    problem, args, num_anchors, key, anchor_box, anchors, solver, options, homotopy, scaling, bounds
):
    # What is tracked: the map and its units, the tracker, and the anchors in its units.
    problem = as_problem(problem)
    plan = _plan(problem, args, homotopy, scaling, bounds)
    solver, per_call = _tracker(solver, options)
    if solver is None and plan.name == "bounded":
        solver = BOUNDED_OPTIONS
    if anchors is None:
        if not (isinstance(num_anchors, int) and num_anchors >= 1):
            raise ValueError(f"num_anchors must be an integer >= 1, got {num_anchors!r}")
        key = jax.random.PRNGKey(0) if key is None else key
        anchors = _draw(problem, plan, num_anchors, key, anchor_box)
    else:
        anchors = plan.to_scaled(anchors)
    return problem, plan, solver, per_call, anchors


def _tracked(
    plan, anchors, solver, per_call, width, devices, progress=None, threads=1, workers=0
) -> TrackResult:
    # The tracker on `anchors` (in the tracker's units), its points back in the problem's.
    r = track_batch(
        None,
        anchors,
        plan.args,
        solver=solver,
        options=per_call,
        width=width,
        devices=devices,
        homotopy=plan.homotopy,
        progress=progress,
        threads=threads,
        workers=workers,
    )
    r = eqx.tree_at(lambda t: t.value, r, plan.from_scaled(r.value))
    if r.curve is not None and plan.scaling is not None:
        y = r.curve.y
        y = jnp.concatenate([y[..., :1], plan.from_scaled(y[..., 1:])], axis=-1)
        r = eqx.tree_at(lambda t: t.curve.y, r, y)
    return r


# Newton's steps of the polish at most, and its stopping test (relative, absolute).
POLISH_ITERS = 6
POLISH_TOL = 1e-13


def _polished(plan, r: TrackResult, anchors, solver) -> TrackResult:
    # The answers of the cheaper map that was tracked (`problem.for_tracking()`), successful
    # or at a bound, polished by Newton's method on the plan's own map; their codes, residuals
    # and Jacobian counts follow. The other paths are left as they ended.
    index = np.flatnonzero(
        np.asarray((r.result == RESULTS.successful) | (r.result == RESULTS.at_bound))
    )
    if index.size == 0:
        return r
    # Padded to a power of two (8 at least), so that few sizes are compiled.
    size = max(8, 1 << int(index.size - 1).bit_length())
    lanes = jnp.asarray(np.concatenate([index, np.full(size - index.size, index[0])]))
    # The tracker's own linear solver where it has one (any AbstractTracker may be given).
    linear_solver = getattr(solver, "linear_solver", None) or AutoLinearSolver()
    linear_solver = linear_solver.resolve(int(anchors.shape[1]))
    w = plan.to_scaled(jnp.asarray(r.value)[lanes])
    landing, codes = _polish_lanes(plan.homotopy, w, anchors[lanes], plan.args, linear_solver)
    done = jnp.asarray(landing.finite)[: index.size]
    keep = jnp.asarray(index)

    def put(full, part):
        part = part[: index.size]
        mask = done.reshape(done.shape + (1,) * (part.ndim - 1))
        return full.at[keep].set(jnp.where(mask, part, full[keep]))

    value = put(jnp.asarray(r.value), plan.from_scaled(landing.w))
    result = jax.tree_util.tree_map(put, r.result, codes)
    stats = dict(r.stats)
    stats["num_jac"] = stats["num_jac"].at[keep].add(landing.num_jac[: index.size])
    return eqx.tree_at(
        lambda t: (t.value, t.result, t.residual, t.stats),
        r,
        (value, result, put(jnp.asarray(r.residual), landing.residual), stats),
    )


@eqx.filter_jit
def _polish_lanes(homotopy, w, a, args, linear_solver):
    def one(w_, a_):
        landing = polish(
            homotopy, w_, a_, args, rtol=POLISH_TOL, atol=POLISH_TOL, max_iters=POLISH_ITERS,
            linear_solver=linear_solver,
        )  # fmt: skip
        return landing, homotopy.answer_result(landing.w, a_, args)

    return jax.vmap(one)(w, a)


def _report(problem, args, plan, r, residual_tol, classify, box, meta) -> SolveReport:
    # Every end point verified by a fresh evaluation, the distinct roots found.
    norms, verdict = _verify(problem, r.value, args)
    norms = np.asarray(norms)
    success = np.asarray(r.succeeded)
    finite = np.isfinite(norms) & np.all(np.isfinite(np.asarray(r.value)), axis=1)
    root = success & finite & (norms <= residual_tol)
    verified = root & np.asarray(verdict.admissible)

    results = r.counts()
    results["successful"] = int(verified.sum())
    results["unverified"] = int((success & ~root).sum())
    results["nonphysical"] = int((root & ~verified).sum())

    solutions = _distinct_solutions(np.asarray(r.value), verified, norms, verdict)
    if classify:
        _classify(problem, solutions, args)
    relate(solutions, problem.angles)
    return SolveReport(
        anchors=int(r.value.shape[0]),
        reached=int(verified.sum()),
        results=results,
        solutions=solutions,
        track=r,
        homotopy=plan.name,
        scaling=plan.scaling,
        bounds=plan.bounds,
        at_bound=results["at_bound"],
        meta=merge(
            problem_metadata(
                problem,
                anchors=int(r.value.shape[0]),
                anchor_box=box,
                homotopy=plan.name,
                scaled=plan.scaling is not None,
            ),
            meta,
        ),
    )


BOUNDED_OPTIONS = NormalFlow(rtol=1e-5, atol=1e-5, restarts=2, max_steps=4000)
"""The default tracking options of the bounded homotopy (see `solve`)."""


def _tracker(solver, options) -> tuple[AbstractTracker | None, dict | None]:
    # `solve`'s `(solver, options)` for `track_batch`. The older spelling passed the
    # tracker, or a dict of NormalFlow's fields, as `options`: taken as the solver, with a
    # warning. Anything else is passed on for `track_batch` to refuse with its own message.
    old = isinstance(options, AbstractTracker) or (
        isinstance(options, dict) and not set(options) <= set(PER_CALL_OPTIONS)
    )
    if not old:
        return solver, options
    if solver is not None:
        raise ValueError("solve: give the tracker as `solver=` only, not also as `options=`")
    warn_once(
        "solve-options",
        "dh.solve(options=<tracker>) is deprecated: pass the tracker as `solver=`; "
        "`options=` now holds only per-call settings (max_steps, record)",
        stacklevel=4,
    )
    return (options if isinstance(options, AbstractTracker) else NormalFlow(**options)), None


def _draw(problem, plan, num_anchors, key, anchor_box):
    # Anchors in the tracker's units: the scaled box when scaled and no box was given.
    if anchor_box is None and plan.scaling is not None:
        return draw_anchors(problem, num_anchors, key, problem.scaled_anchor_box())
    return plan.to_scaled(draw_anchors(problem, num_anchors, key, anchor_box))


def _box_record(problem, plan, anchor_box) -> dict | None:
    # The metadata's `anchor_box`: the box `_draw` draws from, in the units it draws in.
    if callable(anchor_box):
        return {"function": getattr(anchor_box, "__qualname__", type(anchor_box).__name__)}
    if anchor_box is None and plan.scaling is not None:
        return anchor_box_record(*problem.scaled_anchor_box(), "scaled")
    low, high = problem.default_anchor_box() if anchor_box is None else anchor_box
    n = problem.num_unknowns
    low, high = (np.broadcast_to(np.asarray(x, np.float64), (n,)) for x in (low, high))
    return anchor_box_record(low, high, "unknowns")


def _plan_of(problem, args, solve_kwargs: dict):
    # The plan `solve(problem, args, **solve_kwargs)` makes.
    return _plan(
        problem,
        args,
        solve_kwargs.get("homotopy", "auto"),
        solve_kwargs.get("scaling", "auto"),
        solve_kwargs.get("bounds"),
    )


def anchors_meta(problem, args, **solve_kwargs) -> dict:
    """The metadata entries of the anchors `solve_anchors(problem, args, ...,
    **solve_kwargs)` draws, for `solve(..., meta=...)` when they are given explicitly:
    `anchor_box` (`{"low", "high", "units"}`, units "scaled" or "unknowns", or
    `{"function"}` for a drawing function), `homotopy` and `scaled`."""
    problem = as_problem(problem)
    plan = _plan_of(problem, args, solve_kwargs)
    return {
        "anchor_box": _box_record(problem, plan, solve_kwargs.get("anchor_box")),
        "homotopy": plan.name,
        "scaled": plan.scaling is not None,
    }


def solve_anchors(problem, args, num_anchors: int, key, **solve_kwargs) -> jax.Array:
    """The anchors `solve(problem, args, num_anchors=..., key=key, **solve_kwargs)` draws,
    in the unknowns' own (unscaled) units: `Float[Array, "N num_unknowns"]`."""
    problem = as_problem(problem)
    plan = _plan_of(problem, args, solve_kwargs)
    anchors = _draw(problem, plan, num_anchors, key, solve_kwargs.get("anchor_box"))
    return plan.from_scaled(anchors)


class _ScaledResidual(eqx.Module):
    # F̃(w̃) = F(S w̃) / D, with (args, scaling) as its args: one compiled map serves every
    # scaling of the same shapes (a sweep's values each have their own).
    problem: Any

    def __call__(self, w_scaled, args_and_scaling):
        args, scaling = args_and_scaling
        return scaling.scaled_residual(self.problem, w_scaled, args)

    @property
    def tracking_lanes(self) -> str:
        return getattr(self.problem, "tracking_lanes", "vectorised")


@dataclasses.dataclass
class _Plan:
    name: str
    homotopy: Any
    args: Any
    scaling: Scaling | None
    bounds: Bounds | None

    def to_scaled(self, w):
        w = jnp.asarray(w, jnp.float64)
        return w if self.scaling is None else self.scaling.to_scaled(w)

    def from_scaled(self, w):
        return w if self.scaling is None else self.scaling.from_scaled(w)


def _plan(problem: AbstractProblem, args, homotopy, scaling, bounds) -> _Plan:
    # Which map is tracked, in which units: checked before any work starts.
    if homotopy not in ("auto", "fixed-point", "bounded"):
        raise ValueError(f"homotopy must be 'auto', 'fixed-point' or 'bounded', got {homotopy!r}")
    if homotopy == "auto":
        homotopy = problem.default_homotopy
    if isinstance(scaling, str):
        if scaling != "auto":
            raise ValueError(
                f"scaling must be a Scaling, True, False, None or 'auto', got {scaling!r}"
            )
        scaling = problem.default_scaling
    if scaling is True:
        if not hasattr(problem, "scaling"):
            raise ValueError("scaling=True needs a problem with a `scaling(args)` method")
        scaling = problem.scaling(args)
    elif scaling is False:
        scaling = None
    elif scaling is not None and not isinstance(scaling, Scaling):
        raise TypeError(f"scaling must be a Scaling, True, False or None, got {type(scaling)}")
    if scaling is not None and scaling.unknowns.shape != (problem.num_unknowns,):
        raise ValueError(
            f"scaling has {scaling.unknowns.shape[0]} unknowns, the problem {problem.num_unknowns}"
        )
    if bounds is not None and not isinstance(bounds, Bounds):
        raise TypeError(f"bounds must be a Bounds, got {type(bounds)}")
    if homotopy == "fixed-point" and bounds is not None:
        raise ValueError("bounds are used by the bounded homotopy only (homotopy='bounded')")
    if scaling is None:
        fn, fn_args = problem.residual, args
    else:
        fn, fn_args = _ScaledResidual(problem), (args, scaling)
    if homotopy == "fixed-point":
        return _Plan("fixed-point", FixedPointHomotopy(fn), fn_args, scaling, None)
    if not isinstance(problem, DockingProblem):
        raise ValueError(
            "homotopy='bounded' needs a DockingProblem: its Bounds are set in the units of "
            f"q_dot(0), the multipliers and t_f; got {type(problem).__name__}"
        )
    bounds = Bounds() if bounds is None else bounds
    units = Scaling.identity(problem.num_unknowns) if scaling is None else scaling
    center, radius, log = bounds.region(problem, units)
    region = Region(jnp.asarray(center), jnp.asarray(radius), jnp.asarray(log), bounds.width)
    return _Plan("bounded", BoundedHomotopy(fn, region), fn_args, scaling, bounds)
