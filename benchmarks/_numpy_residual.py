"""The docking residuals of `dockhomotopy` written again in plain NumPy, as a scipy user
would write them: same unknowns, same equation order, no JAX.

For the planar manipulator (eq. 29) with absolute link angles, q = (x0, y0, θ1, …, θk),

    f(q) = (x0 + Σ Li cos θi, y0 + Σ Li sin θi, θk),

and a target in uniform motion r_t(t) = r0 + v t.

- `problem1_residual`: Problem 1 with φ = q̇ᵀq̇. The extremals are straight lines
  q(t) = C0 + q̇(0) t, so the flow map is closed-form.
- `problem2_residual`: Problem 2 (soft docking) with φ = q̇ᵀq̇, closed form too:
  p(q_f, t_f) = (q_f − C0)/t_f (eq. 17).
- `weighted_problem1_residual`: Problem 1 with φ = q̇ᵀM(q)q̇, M = I + diag(0, 0, cos²θ),
  shooting with `scipy.integrate.solve_ivp` (the extremals curve).

Each takes `w` and a dict of NumPy parameters made by `numpy_args(args)` from the JAX
`args` of the examples.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp


def numpy_args(args) -> dict:
    """The examples' JAX `args` as float64 NumPy arrays."""
    return {k: np.asarray(v, dtype=np.float64) for k, v in args.items()}


def forward(q, lengths):
    """End-effector pose (x, y, ψ) of the planar manipulator."""
    angles = q[2:]
    return np.array(
        [
            q[0] + lengths @ np.cos(angles),
            q[1] + lengths @ np.sin(angles),
            angles[-1],
        ]
    )


def jacobian(q, lengths):
    """J = ∂f/∂q, shape (3, n)."""
    angles = q[2:]
    k = angles.size
    jac = np.zeros((3, k + 2))
    jac[0, 0] = 1.0
    jac[1, 1] = 1.0
    jac[0, 2:] = -lengths * np.sin(angles)
    jac[1, 2:] = lengths * np.cos(angles)
    jac[2, -1] = 1.0
    return jac


def _jacobian_times(q, p, lengths):
    """∂(J(q) p)/∂q, shape (3, n): the derivative of the end-effector velocity in q."""
    angles = q[2:]
    out = np.zeros((3, q.size))
    out[0, 2:] = -lengths * np.cos(angles) * p[2:]
    out[1, 2:] = -lengths * np.sin(angles) * p[2:]
    return out


def problem1_residual(w, a, match=(0, 1, 2)):
    """Problem 1, φ = q̇ᵀq̇: w = (q̇(0) (n), d (m), t_f).

    Returns [2 q̇_f − Jᵀd (n), f(q_f) − r_t(t_f) (m), −q̇_fᵀq̇_f + d·v (1)], where
    ∂F/∂t_f = −v on the matched components.
    """
    match = np.asarray(match)
    lengths, c0 = a["link_lengths"], a["C0"]
    n, m = c0.size, match.size
    qdot0, d, t_f = w[:n], w[n : n + m], w[-1]
    q_f = c0 + qdot0 * t_f
    jac = jacobian(q_f, lengths)[match]
    target = a["r0"] + a["v"] * t_f
    return np.concatenate(
        [
            2.0 * qdot0 - jac.T @ d,
            (forward(q_f, lengths) - target)[match],
            [-(qdot0 @ qdot0) + d @ a["v"][match]],
        ]
    )


def problem2_residual(w, a, match=(0, 1), match_velocity=(0, 1)):
    """Problem 2 (soft docking), φ = q̇ᵀq̇: w = (q̇(0) (n), d (m), e (m_v), t_f).

    Returns [stationarity (n), F (m), G (m_v), transversality (1)] with
    g = Σ dⱼ uⱼ + Σ eⱼ vⱼ, uⱼ = ∇Fⱼ and vⱼ = ∇Hⱼ in (q_f, t_f), where
    H = J(q_f) p(q_f, t_f) − ṙ_t and p = (q_f − C0)/t_f for straight lines.
    """
    match, match_velocity = np.asarray(match), np.asarray(match_velocity)
    lengths, c0 = a["link_lengths"], a["C0"]
    n, m, mv = c0.size, match.size, match_velocity.size
    qdot0, d, e, t_f = w[:n], w[n : n + m], w[n + m : n + m + mv], w[-1]
    q_f = c0 + qdot0 * t_f
    jac = jacobian(q_f, lengths)
    u = np.concatenate([jac[match], -a["v"][match, None]], axis=1)
    # H's gradient: ∂H/∂q_f = ∂(J p)/∂q + J/t_f, ∂H/∂t_f = J ∂p/∂t_f = −J q̇_f/t_f.
    dh_dq = _jacobian_times(q_f, qdot0, lengths) + jac / t_f
    dh_dt = -(jac @ qdot0) / t_f
    v = np.concatenate([dh_dq[match_velocity], dh_dt[match_velocity, None]], axis=1)
    combination = u.T @ d + v.T @ e
    target = a["r0"] + a["v"] * t_f
    return np.concatenate(
        [
            2.0 * qdot0 - combination[:n],
            (forward(q_f, lengths) - target)[match],
            (jac @ qdot0 - a["v"])[match_velocity],
            [-(qdot0 @ qdot0) - combination[n]],
        ]
    )


# ---------------------------------------------------------------- weighted Lagrangian


def weighted_mass(q):
    """Diagonal of M(q) = I + diag(0, 0, cos²θ1, …, cos²θk)."""
    diag = np.ones(q.size)
    diag[2:] += np.cos(q[2:]) ** 2
    return diag


def weighted_field(tau, y, t_f, n):
    """The Euler–Lagrange ODE of φ = q̇ᵀM(q)q̇ in normalised time τ = t/t_f.

    For the angles M q̈ = ½ ∂(q̇ᵀMq̇)/∂q − Ṁ q̇ gives θ̈ = sin θ cos θ θ̇² / (1 + cos²θ);
    the base coordinates move in straight lines. The last state is the cost ∫φ dt.
    """
    q, qdot = y[:n], y[n : 2 * n]
    qddot = np.zeros(n)
    s, c = np.sin(q[2:]), np.cos(q[2:])
    qddot[2:] = s * c * qdot[2:] ** 2 / (1.0 + c**2)
    phi = qdot @ (weighted_mass(q) * qdot)
    return t_f * np.concatenate([qdot, qddot, [phi]])


def weighted_flow(qdot0, t_f, c0, rtol=1e-12, atol=1e-12):
    """(q_f, q̇_f, cost) of the weighted extremal from C0 with q̇(0) = `qdot0`."""
    n = c0.size
    y0 = np.concatenate([c0, qdot0, [0.0]])
    sol = solve_ivp(
        weighted_field, (0.0, 1.0), y0, method="DOP853", rtol=rtol, atol=atol, args=(t_f, n)
    )
    if not sol.success:
        return np.full(n, np.nan), np.full(n, np.nan), np.nan
    y = sol.y[:, -1]
    return y[:n], y[n : 2 * n], y[-1]


def weighted_problem1_residual(w, a, match=(0, 1), rtol=1e-12, atol=1e-12):
    """Problem 1 with φ = q̇ᵀM(q)q̇, by shooting: w = (q̇(0) (n), d (m), t_f).

    Returns [2 M(q_f) q̇_f − Jᵀd (n), f(q_f) − r_t(t_f) (m), −q̇_fᵀM q̇_f + d·v (1)].
    """
    match = np.asarray(match)
    lengths, c0 = a["link_lengths"], a["C0"]
    n, m = c0.size, match.size
    qdot0, d, t_f = w[:n], w[n : n + m], w[-1]
    q_f, qdot_f, _ = weighted_flow(qdot0, t_f, c0, rtol, atol)
    jac = jacobian(q_f, lengths)[match]
    momentum = 2.0 * weighted_mass(q_f) * qdot_f
    target = a["r0"] + a["v"] * t_f
    return np.concatenate(
        [
            momentum - jac.T @ d,
            (forward(q_f, lengths) - target)[match],
            [-(qdot_f @ (weighted_mass(q_f) * qdot_f)) + d @ a["v"][match]],
        ]
    )
