"""The methods being compared, each run from the same starts and returning an `Outcome`:
dockhomotopy, scipy.optimize.root multistart, optimistix under vmap, CasADi + IPOPT."""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

import dockhomotopy as dh
from benchmarks._common import timed
from benchmarks._measure import Outcome
from benchmarks._multistart import root_all as _root_all

# Tolerances handed to the alternatives: tight enough that a converged run meets the
# verification threshold (||F|| <= 1e-10), as a user aiming at that threshold would set them
# (scipy's, SCIPY_TOL, is in `_multistart`).
OPTX_RTOL, OPTX_ATOL = 1e-10, 1e-12
OPTX_MAX_STEPS = 100


def dockhomotopy_track(
    problem,
    args,
    anchors,
    *,
    repeats: int = 2,
    devices=None,
    threads=1,
    workers=0,
    label="dockhomotopy",
) -> Outcome:
    """`dh.track_batch` on the JAX shooting residual, default options, on `devices`
    (default: the first device only, i.e. one core of a CPU), `threads` per device, or in
    `workers` worker processes (then `threads` must be None). The first call's time, the
    workers' start included, is the compile time."""
    anchors = jnp.asarray(anchors)
    devices = jax.devices()[:1] if devices is None else devices
    result, first, warm = timed(
        lambda: dh.track_batch(
            problem.residual, anchors, args, devices=devices, threads=threads, workers=workers
        ),
        repeats=repeats,
    )
    counts = {k: v for k, v in result.counts().items() if v}
    return Outcome(
        label,
        np.asarray(result.value),
        max(first - warm, 0.0),
        warm,
        note=", ".join(f"{k}: {v}" for k, v in counts.items()),
    )


def scipy_root(residual, a, anchors, method: str, *, label: str | None = None) -> Outcome:
    """`scipy.optimize.root(residual, x0, args=(a,), method=method)` from every anchor,
    timed once (`bench_compare.py` repeats it in rounds).

    No Jacobian is passed (finite differences, scipy's default); `tol=1e-12`.
    """
    t0 = time.perf_counter()
    ws, failures = _root_all(residual, a, anchors, method)
    run = time.perf_counter() - t0
    note = f"{failures} raised" if failures else ""
    return Outcome(label or f"scipy-{method}", ws, 0.0, run, note=note)


def _ready(_):
    return True


def scipy_root_processes(residual, a, anchors, method: str, processes: int) -> Outcome:
    """`scipy_root` multistart spread over `processes` worker processes (spawned, so that
    no JAX thread is forked), timed once; the workers' start-up is not timed."""
    import multiprocessing

    anchors = np.asarray(anchors, dtype=np.float64)
    chunks = [c for c in np.array_split(anchors, 4 * processes) if len(c)]
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        pool.map(_ready, range(processes))
        t0 = time.perf_counter()
        parts = pool.starmap(_root_all, [(residual, a, c, method) for c in chunks])
        run = time.perf_counter() - t0
    ws = np.concatenate([w for w, _ in parts])
    failures = sum(f for _, f in parts)
    note = f"{processes} processes" + (f", {failures} raised" if failures else "")
    return Outcome(f"scipy-{method}-cores ({processes} processes)", ws, 0.0, run, note=note)


def _optx_solver(name: str):
    if name == "newton":
        return optx.Newton(rtol=OPTX_RTOL, atol=OPTX_ATOL)
    if name == "lm":
        return optx.LevenbergMarquardt(rtol=OPTX_RTOL, atol=OPTX_ATOL)
    raise ValueError(name)


@eqx.filter_jit
def _optx_batch(residual, solver, anchors, args):
    def one(y0):
        if isinstance(solver, optx.AbstractLeastSquaresSolver):
            sol = optx.least_squares(
                residual, solver, y0, args, throw=False, max_steps=OPTX_MAX_STEPS
            )
        else:
            sol = optx.root_find(residual, solver, y0, args, throw=False, max_steps=OPTX_MAX_STEPS)
        return sol.value, sol.stats["num_steps"]

    return jax.vmap(one)(anchors)


def optimistix_solve(problem, args, anchors, name: str, *, repeats: int = 2) -> Outcome:
    """optimistix `Newton` (`root_find`) or `LevenbergMarquardt` (`least_squares`) under
    `jax.vmap`, on the same JAX residual, from every anchor at once."""
    solver = _optx_solver(name)
    anchors = jnp.asarray(anchors)
    (ws, steps), first, warm = timed(
        lambda: _optx_batch(problem.residual, solver, anchors, args), repeats=repeats
    )
    steps = np.asarray(steps)
    return Outcome(
        f"optimistix-{name}",
        np.asarray(ws),
        max(first - warm, 0.0),
        warm,
        note=f"mean steps {steps.mean():.1f}, max {steps.max()}",
    )


# ---------------------------------------------------------------- CasADi + IPOPT


def casadi_available() -> bool:
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _casadi_problem1_residual(ca, a, match=(0, 1, 2)):
    """Example 1's necessary conditions F(w) (the same as `_numpy_residual.problem1_residual`)
    as a CasADi SX expression in w."""
    lengths, c0 = a["link_lengths"], a["C0"]
    n, m = c0.size, len(match)
    q = ca.SX.sym("q", n)
    angles = q[2:]
    pose = ca.vertcat(
        q[0] + sum(lengths[i] * ca.cos(angles[i]) for i in range(lengths.size)),
        q[1] + sum(lengths[i] * ca.sin(angles[i]) for i in range(lengths.size)),
        angles[-1],
    )
    pose = ca.vertcat(*[pose[j] for j in match])
    kinematics = ca.Function("f", [q], [pose, ca.jacobian(pose, q)])

    w = ca.SX.sym("w", n + m + 1)
    qdot0, d, t_f = w[:n], w[n : n + m], w[-1]
    q_f = c0 + qdot0 * t_f
    f_q, jac = kinematics(q_f)
    target = ca.DM(a["r0"][list(match)]) + ca.DM(a["v"][list(match)]) * t_f
    velocity = ca.DM(a["v"][list(match)])
    residual = ca.vertcat(
        2 * qdot0 - jac.T @ d,
        f_q - target,
        -ca.dot(qdot0, qdot0) + ca.dot(d, velocity),
    )
    return w, residual


def casadi_ipopt(a, anchors, *, match=(0, 1, 2)) -> Outcome:
    """IPOPT (through CasADi, exact derivatives by CasADi's AD) on the feasibility problem
    min 0 s.t. F(w) = 0 for Example 1's necessary conditions, from every anchor."""
    import casadi as ca

    t0 = time.perf_counter()
    w, residual = _casadi_problem1_residual(ca, a, match)
    options = {
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.tol": 1e-12,
        "ipopt.constr_viol_tol": 1e-12,
        "ipopt.max_iter": 200,
    }
    solver = ca.nlpsol("docking", "ipopt", {"x": w, "f": 0, "g": residual}, options)
    zeros = np.zeros(residual.shape[0])
    setup = time.perf_counter() - t0
    anchors = np.asarray(anchors, dtype=np.float64)
    ws = np.full_like(anchors, np.nan)
    t0 = time.perf_counter()
    for i, x0 in enumerate(anchors):
        sol = solver(x0=x0, lbg=zeros, ubg=zeros)
        ws[i] = np.asarray(sol["x"]).ravel()
    run = time.perf_counter() - t0
    return Outcome("casadi-ipopt", ws, setup, run, note="feasibility NLP of F(w) = 0")
