"""Direct collocation of the soft docking problems with CasADi and IPOPT: a check that no
homotopy wrote.

The problem of `dockhomotopy.soft_docking_example` is written again from its statement, not
from the package's residual: minimise ∫₀^{t_f} (c₁ q̇ᵀq̇ + c₂ q̈ᵀq̈) dt over the motions of the
planar arm (absolute link angles, f(q) = (x₀ + Σ Lᵢ cos θᵢ, y₀ + Σ Lᵢ sin θᵢ, θ_k)) from
q(0) = C₀ at rest, with the pose (Problem 1) or the pose and velocity (Problem 2) of the
target r₀ + v t matched at a free t_f.

The state is (q, q̇, q̈), the control the jerk q⃛, the time normalised to [0, 1] with t_f an
unknown. Hermite–Simpson collocation (separated form: the states at the mesh points and the
midpoints, the control at both), the cost by Simpson's rule: the discretisation error of the
cost is O(h⁴). No optimality conditions are used: IPOPT finds a local minimum of the
discretised problem from a first guess.
"""

from __future__ import annotations

import numpy as np


def _forward(ca, q, lengths):
    k = len(lengths)
    angles = [q[2 + i] for i in range(k)]
    x = q[0] + sum(lengths[i] * ca.cos(angles[i]) for i in range(k))
    y = q[1] + sum(lengths[i] * ca.sin(angles[i]) for i in range(k))
    return ca.vertcat(x, y, angles[-1])


def _velocity(ca, q, qdot, lengths):
    k = len(lengths)
    x = qdot[0] - sum(lengths[i] * ca.sin(q[2 + i]) * qdot[2 + i] for i in range(k))
    y = qdot[1] + sum(lengths[i] * ca.cos(q[2 + i]) * qdot[2 + i] for i in range(k))
    return ca.vertcat(x, y, qdot[1 + k])


def collocate(
    args: dict,
    *,
    kind: int,
    match,
    match_velocity=(),
    c1: float = 1.0,
    c2: float = 1.0,
    intervals: int = 50,
    guess=None,
    tol: float = 1e-12,
    fixed_t_f: float | None = None,
) -> dict:
    """Solve the soft docking problem by Hermite–Simpson collocation on `intervals` equal
    intervals.

    **Arguments:**

    - `args`: the example's parameters (NumPy or JAX arrays: `r0`, `v`, `link_lengths`,
        `C0`).
    - `kind`: 1 (pose) or 2 (pose and velocity); `match`, `match_velocity`: the matched
        components.
    - `c1`, `c2`: the weights of φ = c₁q̇ᵀq̇ + c₂q̈ᵀq̈.
    - `intervals`: the mesh size N.
    - `guess`: `(ts, q, qdot, qddot, t_f)` sampled on any grid (interpolated onto the mesh),
        or None for a straight line from C₀ towards the target's pose at t = 1.
    - `tol`: IPOPT's tolerance.
    - `fixed_t_f`: if given, t_f is fixed at this value instead of free.

    **Returns:** a dict with `t_f`, `cost`, `status` (IPOPT's return status), `success`,
    `ts` (2N + 1 points with midpoints), `q`, `qdot`, `qddot`, `qdddot` on them,
    `iterations`.
    """
    import casadi as ca

    r0 = np.asarray(args["r0"], dtype=np.float64)
    v = np.asarray(args["v"], dtype=np.float64)
    lengths = [float(x) for x in np.asarray(args["link_lengths"])]
    c0 = np.asarray(args["C0"], dtype=np.float64)
    n = c0.size
    big_n = intervals
    h = 1.0 / big_n
    opti = ca.Opti()
    q = opti.variable(n, 2 * big_n + 1)
    qd = opti.variable(n, 2 * big_n + 1)
    qdd = opti.variable(n, 2 * big_n + 1)
    jerk = opti.variable(n, 2 * big_n + 1)
    t_f = opti.variable()

    def running(i):
        return c1 * ca.sumsqr(qd[:, i]) + c2 * ca.sumsqr(qdd[:, i])

    cost = 0
    for k in range(big_n):
        i, mid, j = 2 * k, 2 * k + 1, 2 * k + 2
        f = {p: ca.vertcat(qd[:, p], qdd[:, p], jerk[:, p]) * t_f for p in (i, mid, j)}
        x = {p: ca.vertcat(q[:, p], qd[:, p], qdd[:, p]) for p in (i, mid, j)}
        opti.subject_to(x[mid] == (x[i] + x[j]) / 2 + h / 8 * (f[i] - f[j]))
        opti.subject_to(x[j] == x[i] + h / 6 * (f[i] + 4 * f[mid] + f[j]))
        cost = cost + t_f * h / 6 * (running(i) + 4 * running(mid) + running(j))
    opti.subject_to(q[:, 0] == c0)
    opti.subject_to(qd[:, 0] == 0)
    end = 2 * big_n
    pose = _forward(ca, q[:, end], lengths) - (r0 + v * t_f)
    for i in match:
        opti.subject_to(pose[i] == 0)
    if kind == 2:
        rdot = _velocity(ca, q[:, end], qd[:, end], lengths) - v
        for i in match_velocity:
            opti.subject_to(rdot[i] == 0)
    opti.subject_to(t_f >= 1e-3)
    if fixed_t_f is not None:
        opti.subject_to(t_f == fixed_t_f)
    opti.minimize(cost)

    taus = np.linspace(0.0, 1.0, 2 * big_n + 1)
    if guess is None:
        pose_1 = r0 + v
        target_q = np.concatenate([[0.0, 0.0], np.full(n - 2, pose_1[2])])
        target_q[0] = pose_1[0] - sum(lengths) * np.cos(pose_1[2])
        target_q[1] = pose_1[1] - sum(lengths) * np.sin(pose_1[2])
        g_q = c0[:, None] + (target_q - c0)[:, None] * taus[None, :]
        g_tf = 1.0 if fixed_t_f is None else fixed_t_f
        g_qd, g_qdd = np.tile((target_q - c0)[:, None] / g_tf, (1, taus.size)), 0 * g_q
    else:
        ts, gq, gqd, gqdd, g_tf = guess
        s = np.asarray(ts) / g_tf
        interp = lambda y: np.stack([np.interp(taus, s, np.asarray(y)[:, i]) for i in range(n)])
        g_q, g_qd, g_qdd = interp(gq), interp(gqd), interp(gqdd)
    opti.set_initial(q, g_q)
    opti.set_initial(qd, g_qd)
    opti.set_initial(qdd, g_qdd)
    opti.set_initial(t_f, g_tf)
    opti.solver(
        "ipopt",
        {"print_time": False},
        {"print_level": 0, "tol": tol, "max_iter": 3000, "sb": "yes"},
    )
    try:
        sol = opti.solve()
        value, success = sol.value, True
    except RuntimeError:
        value, success = opti.debug.value, False
    stats = opti.stats()
    return {
        "t_f": float(value(t_f)),
        "cost": float(value(cost)),
        "status": stats.get("return_status"),
        "success": success,
        "iterations": int(stats.get("iter_count", -1)),
        "ts": taus * float(value(t_f)),
        "q": np.asarray(value(q)).T,
        "qdot": np.asarray(value(qd)).T,
        "qddot": np.asarray(value(qdd)).T,
        "qdddot": np.asarray(value(jerk)).T,
    }


def unknowns_from_collocation(problem, args, out):
    """A first guess of a `SoftDockingProblem`'s unknowns (q_f, q̇_f, d, e, t_f) from a
    collocation solution: its end state and t_f, and the multipliers with which the
    extremal through that end state best returns to (C₀, V₀) at t = 0 (least squares; for
    the mix, whose flow is linear, one Gauss–Newton step solves it). The collocation's own
    estimate of q⃛(t_f) is too rough for the multipliers (the control at the mesh's end)."""
    import jax
    import jax.numpy as jnp

    n, m = problem.num_coordinates, len(problem.match)
    head = jnp.concatenate([jnp.asarray(out["q"][-1]), jnp.asarray(out["qdot"][-1])])
    t_f = jnp.reshape(jnp.asarray(out["t_f"]), (1,))
    multipliers = jnp.zeros(problem.num_conditions)

    def rows(lam):
        r = problem.residual(jnp.concatenate([head, lam, t_f]), args)[: 2 * n]
        return r, r

    step = jax.jit(jax.jacfwd(rows, has_aux=True))
    for _ in range(3):
        jac, r = step(multipliers)
        multipliers = multipliers - jnp.linalg.lstsq(jac, r)[0]
    return problem.join(head[:n], head[n:], multipliers[:m], multipliers[m:], t_f[0])
