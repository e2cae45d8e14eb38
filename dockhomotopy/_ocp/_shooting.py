"""Integration of the extremal family: the flow map (q̇(0), t_f) ↦ (q(t_f), q̇(t_f)) (eq. 16)."""

import dataclasses

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, PyTree, Scalar

from .._sequential import LANE_CHOICES, lane_by_lane
from ._euler_lagrange import EulerLagrange


def _normalised_field(tau, y, data):
    # t = t_f τ: dy/dτ = t_f dy/dt. Integrating over τ ∈ [0, 1] keeps the interval fixed,
    # so a zero, negative or odd t_f met along a homotopy curve still evaluates.
    euler_lagrange, t_f, args = data
    dy = euler_lagrange.vector_field(t_f * tau, y, args)
    return tuple(t_f * d for d in dy)


def _variational_field(tau, y, data):
    # The flow's state s = (q, q̇, c, t_f), with t_f a constant of the motion, and its
    # derivatives in z = (q̇(0), t_f): P = ∂s/∂z and, if y has it, H = ∂²s/∂z². With
    # G(τ, s) = t_f f(t_f τ, (q, q̇, c)) (the normalised field), dP/dτ = DG P and
    # dH/dτ = D²G[P, P] + DG H, each formed by forward mode through G alone.
    equations, _, args = data
    s = y[0]
    n = (s.shape[0] - 2) // 2

    def field(s_):
        q, qdot, c, t_f = s_[:n], s_[n : 2 * n], s_[2 * n], s_[2 * n + 1]
        dq, dqdot, dc = equations.vector_field(t_f * tau, (q, qdot, c), args)
        constant = jnp.zeros((1,), s_.dtype)  # dt_f/dτ
        return jnp.concatenate([t_f * dq, t_f * dqdot, jnp.reshape(t_f * dc, (1,)), constant])

    def first(s_, p_):
        # G(s) and DG(s) P, one column of P per direction.
        tangent = lambda v: jax.jvp(field, (s_,), (v,))
        return jax.vmap(tangent, in_axes=1, out_axes=(None, 1))(p_)

    if len(y) == 2:
        return first(s, y[1])
    _, p, h = y
    # d/dε of (G, DG P) at (s + ε P_j, P + ε H_j), for each direction j: the second term's
    # tangent is D²G[P, P_j] + DG H_j.
    second = lambda p_j, h_j: jax.jvp(first, (s, p), (p_j, h_j))
    (g, dp), (_, dh) = jax.vmap(second, in_axes=(1, 2), out_axes=((None, None), (1, 2)))(p, h)
    return g, dp, dh


class _FlowNorm(eqx.Module):
    # The step-size controller's norm of a variational state: that of (q, q̇, c) alone,
    # as for the flow by itself, so that both take the same steps.
    n: int = eqx.field(static=True)

    def __call__(self, error):
        s = error[0]
        n = self.n
        return optx.rms_norm((s[:n], s[n : 2 * n], s[2 * n]))


class Shooting(eqx.Module):
    """How the extremal from q(0) = C₀, q̇(0) = v is integrated (diffrax options).

    The Euler–Lagrange ODE is integrated over the normalised time τ = t/t_f ∈ [0, 1],
    with the cost ∫φ dt alongside. Derivatives are forward mode
    (`diffrax.ForwardMode`), so `jax.jacfwd` of anything built on it works, and a failed
    solve does not raise (`throw=False`): it comes back as `ok = False`, which the
    residuals turn into NaN.

    By default the step size is adaptive (PID control). With `steps` set, the interval
    is cut into that many equal steps instead, with no error control: meant for
    Lagrangians whose extremals a Runge–Kutta method integrates exactly, such as
    φ = q̇ᵀq̇ (straight lines, q̈ = 0), for which `Shooting.straight_lines()` takes one
    Euler step. That is exact to rounding and, under `jacfwd` and `vmap`, about 25x
    cheaper than an adaptive Tsit5 solve that also takes one step (measured on CPU).

    **Fields:**

    - `solver`: a diffrax solver; default `diffrax.Tsit5()`.
    - `rtol`, `atol`: tolerances of the PID step-size controller.
    - `dt0`: the first step in normalised time (the interval has length 1).
    - `max_steps`: the step budget of one solve.
    - `steps`: if given, a fixed number of equal steps (no error control).
    - `tracking_tol`: the looser tolerance (rtol = atol) of the copy that `for_tracking`
        gives, or None to track on these tolerances. For a `DockingProblem`, `dh.solve`
        tracks the zero curves on that cheaper map and polishes each answer by Newton's
        method on this one (see `AbstractProblem.for_tracking`). A `SoftDockingProblem`
        tracks on `rtol`, `atol`: there the polish cost more than the looser solve saved.
    - `lanes`: how an adaptive solve runs under `vmap` (the tracker's lanes). Under `vmap`
        diffrax's step loop runs until its slowest lane ends, and each step costs every
        lane; `"sequential"` integrates the lanes one after another instead, each with its
        own number of steps, their derivatives included (`jax.lax.map` through a custom
        batching rule). `"vectorised"` keeps the batched loop. `"auto"` (default): on a
        CPU backend, the second derivatives (the Jacobian of Problem 2's residual, in
        `flow_derivatives`' custom JVP) are sequential, the rest vectorised; elsewhere
        all is vectorised (a GPU needs the lanes side by side). Measured on CPU
        (`benchmarks/README.md`, "Session 16"): a lane of that Jacobian costs tens of
        milliseconds and varies with the lane, and one by one the weighted Problem 2
        gained 1.7x; a lane of the flow alone or of its first derivatives costs about a
        millisecond, and one by one the weighted Problem 1 lost 1.5x to each lane's
        fixed cost. Fixed `steps` are always vectorised: every lane takes the same steps.
    """

    solver: diffrax.AbstractSolver = diffrax.Tsit5()
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    dt0: float = eqx.field(static=True, default=1.0)
    max_steps: int = eqx.field(static=True, default=4096)
    steps: int | None = eqx.field(static=True, default=None)
    tracking_tol: float | None = eqx.field(static=True, default=1e-7)
    lanes: str = eqx.field(static=True, default="auto")

    def __check_init__(self):
        if self.lanes not in LANE_CHOICES:
            raise ValueError(
                f"Shooting: `lanes` must be one of {', '.join(map(repr, LANE_CHOICES))}, "
                f"got {self.lanes!r}"
            )
        if self.steps is not None and not (isinstance(self.steps, int) and self.steps >= 1):
            raise ValueError(
                f"Shooting: `steps` must be None or an integer >= 1, got {self.steps!r}"
            )
        tol = self.tracking_tol
        if tol is not None and not (
            isinstance(tol, (int, float)) and not isinstance(tol, bool) and np.isfinite(tol)
            and 0 < tol < 1
        ):  # fmt: skip
            raise ValueError(
                f"Shooting: `tracking_tol` must be None or a number in (0, 1), got {tol!r}"
            )

    def for_tracking(self) -> "Shooting":
        """The cheaper integration a zero curve is tracked with: these options with
        rtol = atol = `tracking_tol` (never tighter than `rtol`, `atol`), and no
        `tracking_tol` of its own. Itself where there is nothing to gain: fixed `steps`,
        or `tracking_tol` None or no looser than `rtol` and `atol`. An adaptive solve's
        steps, and so the cost of the tracker's Jacobians, grow as the tolerance shrinks.
        """
        tol = self.tracking_tol
        if self.steps is not None or tol is None or tol <= max(self.rtol, self.atol):
            return self
        return dataclasses.replace(
            self, rtol=max(self.rtol, tol), atol=max(self.atol, tol), tracking_tol=None
        )

    def sequential(self, order: int = 2) -> bool:
        """Whether `vmap` integrates the lanes one after another (`lanes`) where the flow's
        derivatives of this order are formed: 0 for the flow alone, 1 for its first
        derivatives (`flow_derivatives`), 2 for their derivatives (the tracker's
        Jacobian of Problem 2's residual)."""
        if self.steps is not None or self.lanes == "vectorised":
            return False
        if self.lanes == "sequential":
            return True
        return order >= 2 and jax.default_backend() == "cpu"

    @classmethod
    def straight_lines(cls) -> "Shooting":
        """One Euler step over [0, 1]: exact when the extremals are straight lines."""
        return cls(solver=diffrax.Euler(), steps=1)

    def _solve(self, euler_lagrange, c0, qdot0, t_f, args, saveat):
        y0 = (c0, qdot0, jnp.zeros((), jnp.result_type(c0, qdot0, t_f)))
        return self._diffeqsolve(euler_lagrange, y0, t_f, args, saveat)

    def _diffeqsolve(
        self, equations, y0, t_f, args, saveat, field=_normalised_field, norm=optx.rms_norm
    ):
        # Any equations with a `vector_field(t, y, args)` over the normalised time (or
        # `_variational_field` over them, with its `_FlowNorm`).
        # **Returns:** `(ys, ok, num_steps)`, ys NaN where the solve failed. A non-finite
        # y0 or t_f is integrated from zeros over t_f = 0 instead (one step, then reported
        # failed): an adaptive solve of NaN rejects every step until `max_steps`
        # (measured: one such lane of a vectorised batch of 8 made it 30x slower).
        finite = jnp.all(jnp.isfinite(t_f))
        for y in y0:
            finite = finite & jnp.all(jnp.isfinite(y))
        y0 = tuple(jnp.where(finite, y, jnp.zeros_like(y)) for y in y0)
        t_f = jnp.where(finite, t_f, jnp.zeros_like(t_f))
        if self.steps is None:
            controller = diffrax.PIDController(rtol=self.rtol, atol=self.atol, norm=norm)
            dt0, max_steps = self.dt0, self.max_steps
        else:
            controller = diffrax.ConstantStepSize()
            dt0, max_steps = 1.0 / self.steps, self.steps
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            self.solver,
            t0=0.0,
            t1=1.0,
            dt0=dt0,
            y0=y0,
            args=(equations, t_f, args),
            saveat=saveat,
            stepsize_controller=controller,
            adjoint=diffrax.ForwardMode(),
            max_steps=max_steps,
            throw=False,
        )
        ok = finite & (sol.result == diffrax.RESULTS.successful)
        return tuple(jnp.where(ok, y, jnp.nan) for y in sol.ys), ok, sol.stats["num_steps"]

    def flow(
        self,
        euler_lagrange: EulerLagrange,
        c0: Float[Array, " n"],
        qdot0: Float[Array, " n"],
        t_f: Scalar,
        args: PyTree,
    ) -> tuple[Float[Array, " n"], Float[Array, " n"], Scalar, Bool[Array, ""]]:
        """The end of the extremal: the flow map (p₁, p₂) of eq. 16 and the cost.

        **Arguments:**

        - `euler_lagrange`: the equations of the extremals.
        - `c0`: the initial configuration C₀.
        - `qdot0`: the initial velocity q̇(0).
        - `t_f`: the final time (any real number).
        - `args`: passed to φ.

        **Returns:**

        `(q_f, qdot_f, cost, ok)`: q(t_f), q̇(t_f), ∫₀^{t_f} φ dt, and whether the ODE
        solve succeeded. Where it did not, the first three are NaN.
        """
        if not self.sequential(0):
            return _plain_flow(self, euler_lagrange, c0, qdot0, t_f, args)
        return _flow_one_by_one(self, euler_lagrange, c0, qdot0, t_f, args)

    def flow_derivatives(
        self,
        euler_lagrange: EulerLagrange,
        c0: Float[Array, " n"],
        qdot0: Float[Array, " n"],
        t_f: Scalar,
        args: PyTree,
    ) -> tuple[Float[Array, " 2n+1"], Float[Array, "2n+1 n+1"], Bool[Array, ""]]:
        """The end of the extremal and its first derivatives in (q̇(0), t_f).

        For an adaptive solve, the derivatives are those of the Runge–Kutta steps the flow
        takes, with their sizes held: the variational equations, integrated alongside the
        flow on its own steps (to rounding, forward mode through the solve, without the
        derivatives of the step-size control; measured 1.2-1.3x cheaper for first
        derivatives and 1.5x for second ones, `benchmarks/README.md`, "Session 17"). For
        fixed `steps` they are forward mode through the steps. Differentiating the result
        again, as the tracker's Jacobian of Problem 2's residual does, goes through a
        custom JVP: it forms the second derivatives in (q̇(0), t_f) once, from the primal
        point alone, and contracts them with every tangent. Plain nested forward mode
        would carry each of the Jacobian's tangents through the integration, the
        multipliers' directions included, in which the flow does not vary. Tangents in
        `c0`, `args` or the Lagrangian (the implicit function theorem's derivatives in
        `args`) fall back to plain forward mode.

        **Arguments:** as for `flow` (`c0` and `qdot0` of shape `(n,)`).

        **Returns:**

        `(y_f, jac, ok)`: y_f = (q(t_f), q̇(t_f), cost), shape `(2n + 1,)`; its Jacobian in
        (q̇(0), t_f), shape `(2n + 1, n + 1)`; and whether the ODE solve succeeded (where
        it did not, `y_f` is NaN and `jac`, the derivative of that NaN fill, is zero: test
        `ok`).
        """
        return _flow_derivatives(self, euler_lagrange, c0, qdot0, t_f, args)

    def integrate(
        self, equations, y0: tuple, t_f: Scalar, args: PyTree, ts=None
    ) -> tuple[tuple, Bool[Array, ""]]:
        """Integrate any `equations.vector_field(t, y, args)` from y(0) = `y0` to t_f.

        This is how the second-order extremals of [`dockhomotopy.EulerPoisson`][] are
        integrated, with the same options, normalised time and forward-mode derivatives as
        the first-order flow.

        **Arguments:**

        - `equations`: a Module with `vector_field(t, y, args)`, `y` a tuple of arrays.
        - `y0`: the state at t = 0.
        - `t_f`: the final time (any real number).
        - `args`: passed to the vector field.
        - `ts`: if given, physical times in [0, t_f] to sample at instead of t_f alone.

        **Returns:**

        `(y, ok)`: the state at t_f (each leaf with a leading axis of `len(ts)` when `ts` is
        given) and whether the solve succeeded; the state is NaN where it did not.
        """
        if self.steps is not None:
            raise ValueError("Shooting.integrate: fixed steps are for straight-line extremals")
        saveat = diffrax.SaveAt(t1=True) if ts is None else diffrax.SaveAt(ts=jnp.asarray(ts) / t_f)
        ys, ok, _ = self._diffeqsolve(equations, y0, t_f, args, saveat)
        return (ys if ts is not None else tuple(y[-1] for y in ys)), ok

    def _fixed_steps(self, euler_lagrange, c0, qdot0, t_f, args):
        # The solver's own steps, called directly: with no error control there is nothing
        # for diffeqsolve's loop to decide, and under jacfwd and vmap its bookkeeping cost
        # more than the step itself (measured: 1.7 -> 1.2 us per lane for Example 1).
        dtype = jnp.result_type(c0, qdot0, t_f)
        y = (c0, qdot0, jnp.zeros((), dtype))
        term = diffrax.ODETerm(_normalised_field)
        data = (euler_lagrange, t_f, args)
        dt = 1.0 / self.steps
        solver = self.solver
        if getattr(solver, "scan_kind", "lax") is None:
            # A Runge–Kutta solver loops over its stages; its default loop is reverse-mode
            # only, and the shooting is differentiated in forward mode.
            solver = eqx.tree_at(lambda s: s.scan_kind, solver, "lax", is_leaf=lambda x: x is None)
        solver_state = solver.init(term, 0.0, dt, y, data)

        def one(i, carry):
            y, solver_state, ok = carry
            t0 = i * dt
            y, _, _, solver_state, result = solver.step(
                term, t0, t0 + dt, y, data, solver_state, False
            )
            return y, solver_state, ok & (result == diffrax.RESULTS.successful)

        carry = (y, solver_state, jnp.array(True))
        if self.steps <= 8:
            for i in range(self.steps):
                carry = one(i, carry)
        else:
            carry = jax.lax.fori_loop(0, self.steps, one, carry)
        y, _, ok = carry
        ok = ok & jnp.all(jnp.isfinite(y[0])) & jnp.all(jnp.isfinite(y[1]))
        return y, ok

    def trajectory(
        self,
        euler_lagrange: EulerLagrange,
        c0: Float[Array, " n"],
        qdot0: Float[Array, " n"],
        t_f: Scalar,
        args: PyTree,
        ts: Float[Array, " T"],
    ) -> tuple[Float[Array, "T n"], Float[Array, "T n"], Float[Array, " T"]]:
        """The extremal sampled at physical times `ts` ⊂ [0, t_f].

        **Returns:**

        `(q, qdot, cost)` at each time in `ts`; NaN where the solve failed.
        """
        ts = jnp.asarray(ts)
        taus = ts / t_f
        ys, _, _ = self._solve(euler_lagrange, c0, qdot0, t_f, args, diffrax.SaveAt(ts=taus))
        return ys


def _plain_flow(shooting, euler_lagrange, c0, qdot0, t_f, args):
    # The flow map as `Shooting.flow` documents it, every lane of a `vmap` side by side.
    if shooting.steps is not None:
        (q_f, qdot_f, cost), ok = shooting._fixed_steps(euler_lagrange, c0, qdot0, t_f, args)
    else:
        ys, ok, _ = shooting._solve(euler_lagrange, c0, qdot0, t_f, args, diffrax.SaveAt(t1=True))
        q_f, qdot_f, cost = (y[-1] for y in ys)
    q_f, qdot_f, cost = (jnp.where(ok, y, jnp.nan) for y in (q_f, qdot_f, cost))
    return q_f, qdot_f, cost, ok


def _first_order(shooting, euler_lagrange, c0, z, args):
    # y_f and its Jacobian in z = (q̇(0), t_f).
    if shooting.steps is None:
        y_f, jac, _, ok = _variational(shooting, euler_lagrange, c0, z, args, order=1)
        return y_f, jac, ok
    # Fixed steps: forward mode through the steps themselves.
    n = z.shape[0] - 1

    def end(z_):
        q_f, qdot_f, cost, ok = _plain_flow(shooting, euler_lagrange, c0, z_[:n], z_[n], args)
        y_f = jnp.concatenate([q_f, qdot_f, jnp.reshape(cost, (1,))])
        return y_f, (y_f, ok)

    jac, (y_f, ok) = jax.jacfwd(end, has_aux=True)(z)
    return y_f, jac, ok


def _second_order(shooting, euler_lagrange, c0, z, args):
    # y_f, its Jacobian and its second derivatives in z.
    if shooting.steps is None:
        return _variational(shooting, euler_lagrange, c0, z, args, order=2)

    def first(z_):
        y_f, jac, ok = _first_order(shooting, euler_lagrange, c0, z_, args)
        return jac, (y_f, jac, ok)

    second, (y_f, jac, ok) = jax.jacfwd(first, has_aux=True)(z)
    return y_f, jac, second, ok


def _variational(shooting, euler_lagrange, c0, z, args, order):
    # An adaptive solve's y_f and its derivatives in z up to `order` (1 or 2), with the
    # variational equations integrated alongside the flow (`_variational_field`), on the
    # flow's own steps (`_FlowNorm`). These are the derivatives of the Runge–Kutta steps
    # taken, with the step sizes held: forward mode through the adaptive solve also
    # carries every tangent through the solver's bookkeeping and its controller, which
    # made second derivatives 1.5x dearer (`benchmarks/README.md`, "Session 17"). Returns
    # `(y_f, jac, second, ok)`, second None for order 1; where the solve failed y_f is NaN
    # and the derivatives zero, as forward mode through `_plain_flow` gives.
    n = z.shape[0] - 1
    y0 = _variational_start(c0, z, order)
    ys, ok, _ = shooting._diffeqsolve(
        euler_lagrange, y0, z[n], args, diffrax.SaveAt(t1=True), _variational_field, _FlowNorm(n)
    )
    ends = [y[-1, : 2 * n + 1] for y in ys]
    derivatives = [jnp.where(ok, d, jnp.zeros_like(d)) for d in ends[1:]]
    second = derivatives[1] if order == 2 else None
    return ends[0], derivatives[0], second, ok


def _variational_start(c0, z, order):
    # The variational state at τ = 0: s = (C₀, q̇(0), 0, t_f), P = ∂s/∂z (ones where s
    # holds z) and, for order 2, H = 0.
    n = z.shape[0] - 1
    dtype = jnp.result_type(c0, z)
    s0 = jnp.concatenate([c0, z[:n], jnp.zeros((1,), dtype), z[n:]])
    p0 = jnp.zeros((2 * n + 2, n + 1), dtype)
    p0 = p0.at[n : 2 * n, :n].set(jnp.eye(n, dtype=dtype)).at[2 * n + 1, n].set(1.0)
    if order == 1:
        return s0, p0
    return s0, p0, jnp.zeros((2 * n + 2, n + 1, n + 1), dtype)


def _in_z(primals, tangents):
    # For the custom JVPs below: (z, t_z), the point (q̇(0), t_f) and its tangent, or None
    # where the tangents move the problem's data (C₀, args, the Lagrangian, the options):
    # the implicit function theorem's derivatives in `args`, which take plain forward mode.
    _, _, _, qdot0, t_f, _ = primals
    t_shooting, t_lagrange, t_c0, t_qdot0, t_tf, t_args = tangents
    if any(jax.tree_util.tree_leaves(t) for t in (t_shooting, t_lagrange, t_c0, t_args)):
        return None
    t_qdot0 = jnp.zeros_like(qdot0) if t_qdot0 is None else t_qdot0
    t_tf = jnp.zeros((), qdot0.dtype) if t_tf is None else t_tf
    z = jnp.concatenate([qdot0, jnp.reshape(t_f, (1,))])
    return z, jnp.concatenate([t_qdot0, jnp.reshape(t_tf, (1,))])


@eqx.filter_custom_jvp
def _flow_one_by_one(shooting, euler_lagrange, c0, qdot0, t_f, args):
    return lane_by_lane(_plain_flow, shooting, euler_lagrange, c0, qdot0, t_f, args)


@_flow_one_by_one.def_jvp
def _flow_one_by_one_jvp(primals, tangents):
    in_z = _in_z(primals, tangents)
    if in_z is None:
        return eqx.filter_jvp(_plain_flow, primals, tangents)
    (shooting, euler_lagrange, c0, _, _, args), (z, t_z) = primals, in_z
    n = z.shape[0] - 1
    # The Jacobian in z from the primal point alone, lane by lane, then contracted with
    # each tangent: under the tracker's Jacobian (this rule vmapped over its tangents) the
    # integration runs once per lane with n + 1 directions.
    y_f, jac, ok = lane_by_lane(_first_order, shooting, euler_lagrange, c0, z, args)
    dy = jac @ t_z
    return (y_f[:n], y_f[n : 2 * n], y_f[2 * n], ok), (dy[:n], dy[n : 2 * n], dy[2 * n], None)


def _plain_flow_derivatives(shooting, euler_lagrange, c0, qdot0, t_f, args):
    z = jnp.concatenate([qdot0, jnp.reshape(t_f, (1,))])
    return _first_order(shooting, euler_lagrange, c0, z, args)


@eqx.filter_custom_jvp
def _flow_derivatives(shooting, euler_lagrange, c0, qdot0, t_f, args):
    if not shooting.sequential(1):
        return _plain_flow_derivatives(shooting, euler_lagrange, c0, qdot0, t_f, args)
    return lane_by_lane(_plain_flow_derivatives, shooting, euler_lagrange, c0, qdot0, t_f, args)


@_flow_derivatives.def_jvp
def _flow_derivatives_jvp(primals, tangents):
    in_z = _in_z(primals, tangents)
    if in_z is None:
        return eqx.filter_jvp(_plain_flow_derivatives, primals, tangents)
    (shooting, euler_lagrange, c0, _, _, args), (z, t_z) = primals, in_z
    # The second derivatives in z depend on the primal point alone: under a Jacobian (this
    # rule vmapped over tangents) they are formed once per point and contracted with each
    # tangent, instead of every tangent being carried through the integration.
    if shooting.sequential(2):
        y_f, jac, second, ok = lane_by_lane(_second_order, shooting, euler_lagrange, c0, z, args)
    else:
        y_f, jac, second, ok = _second_order(shooting, euler_lagrange, c0, z, args)
    return (y_f, jac, ok), (jac @ t_z, second @ t_z, None)
