"""Targets that move as things in orbit move: Clohessy–Wiltshire (Hill) relative motion in
closed form, a tumbling orientation, any target given by an ODE of its own (integrated by
diffrax), and a pose made of a position and an orientation.

The frame is Hill's (local vertical, local horizontal) frame of a circular reference orbit
of mean motion n, centred on the reference point: **x radial** (away from the Earth),
**y along-track** (the direction of the orbital motion), in the orbital plane. The robot's
coordinates are read in that frame (its base starts at the reference point and its
attitude is held fixed in the frame); see `docs/formulation.md` for what that leaves out.
"""

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree, Scalar

from ._targets import AbstractTarget


class ClohessyWiltshireTarget(AbstractTarget):
    """A target in Clohessy–Wiltshire (Hill) relative motion, in closed form.

    In Hill's frame of a circular orbit of mean motion n (x radial, y along-track, both in
    the orbital plane) the linearised in-plane equations of relative motion are

        ẍ − 2n ẏ − 3n² x = 0,    ÿ + 2n ẋ = 0,

    and from the state (x₀, y₀, ẋ₀, ẏ₀) at t = 0 their solution is, with c = cos nt and
    s = sin nt,

        x(t) = (4 − 3c) x₀ + (s/n) ẋ₀ + (2/n)(1 − c) ẏ₀,
        y(t) = 6(s − nt) x₀ + y₀ − (2/n)(1 − c) ẋ₀ + (1/n)(4s − 3nt) ẏ₀.

    `__call__` returns (x, y); `velocity` and `acceleration` are the closed-form
    derivatives (exact, and differentiable again by autodiff). 1 − c is evaluated as
    2 sin²(nt/2), so small n t loses no digits. The target drifts along-track by
    −(6n x₀ + 3ẏ₀) per unit time unless ẏ₀ = −2n x₀ (a closed relative orbit).

    The equations linearise two-body gravity about the reference orbit: the error grows
    with the distance from it over the orbit radius (a 20 m offset at 6778 km: a relative
    error of order 1e-6) and with the time (the orbital period is 2π/n, about 92 minutes
    in low Earth orbit). For the nonlinear motion give its ODE to
    [`dockhomotopy.ODETarget`][] ([`dockhomotopy.relative_motion_field`][]).

    Both n and the state are read from `args`, so one compiled residual serves them all.

    **Fields:**

    - `mean_motion_key`: the key of n (rad/s, a scalar > 0) in `args`.
    - `state_key`: the key of (x₀, y₀, ẋ₀, ẏ₀) (m, m/s; shape `(4,)`) in `args`.
    """

    mean_motion_key: str = eqx.field(static=True, default="mean_motion")
    state_key: str = eqx.field(static=True, default="relative_state")

    def _parts(self, t, args):
        n = jnp.asarray(args[self.mean_motion_key])
        x0, y0, vx0, vy0 = jnp.asarray(args[self.state_key])
        nt = n * t
        s, c = jnp.sin(nt), jnp.cos(nt)
        one_minus_c = 2.0 * jnp.sin(0.5 * nt) ** 2
        return n, nt, s, c, one_minus_c, x0, y0, vx0, vy0

    def state(self, t: Scalar, args: PyTree) -> Float[Array, " 4"]:
        """The relative state (x, y, ẋ, ẏ) at time t, in closed form.

        **Arguments:**

        - `t`: the time since the state in `args` (s).
        - `args`: holds n and (x₀, y₀, ẋ₀, ẏ₀).

        **Returns:**

        `(x, y, ẋ, ẏ)`, shape `(4,)`.
        """
        return jnp.concatenate([self(t, args), self.velocity(t, args)])

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " 2"]:
        """(x(t), y(t)): radial and along-track position (m).

        **Arguments:**

        - `t`: the time (s).
        - `args`: holds n and (x₀, y₀, ẋ₀, ẏ₀).

        **Returns:**

        The position, shape `(2,)`.
        """
        n, nt, s, c, omc, x0, y0, vx0, vy0 = self._parts(t, args)
        x = (4.0 - 3.0 * c) * x0 + (s / n) * vx0 + (2.0 / n) * omc * vy0
        y = 6.0 * (s - nt) * x0 + y0 - (2.0 / n) * omc * vx0 + (4.0 * s - 3.0 * nt) / n * vy0
        return jnp.stack([x, y])

    def velocity(self, t: Scalar, args: PyTree) -> Float[Array, " 2"]:
        """(ẋ(t), ẏ(t)), in closed form (m/s)."""
        n, nt, s, c, omc, x0, y0, vx0, vy0 = self._parts(t, args)
        vx = 3.0 * n * s * x0 + c * vx0 + 2.0 * s * vy0
        vy = -6.0 * n * omc * x0 - 2.0 * s * vx0 + (4.0 * c - 3.0) * vy0
        return jnp.stack([vx, vy])

    def acceleration(self, t: Scalar, args: PyTree) -> Float[Array, " 2"]:
        """(ẍ(t), ÿ(t)) = (2n ẏ + 3n² x, −2n ẋ), from the closed forms (m/s²)."""
        n = jnp.asarray(args[self.mean_motion_key])
        x, _ = self(t, args)
        vx, vy = self.velocity(t, args)
        return jnp.stack([2.0 * n * vy + 3.0 * n**2 * x, -2.0 * n * vx])

    def vector_field(
        self, t: Scalar, state: Float[Array, " 4"], args: PyTree
    ) -> Float[Array, " 4"]:
        """The Clohessy–Wiltshire equations as a first-order ODE, d(x, y, ẋ, ẏ)/dt.

        For integrating them (e.g. with [`dockhomotopy.ODETarget`][], as the tests do to
        check the closed form).

        **Arguments:**

        - `t`: the time (unused: the equations are autonomous).
        - `state`: (x, y, ẋ, ẏ), shape `(4,)`.
        - `args`: holds n under `mean_motion_key`.

        **Returns:**

        (ẋ, ẏ, ẍ, ÿ), shape `(4,)`.
        """
        del t
        n = jnp.asarray(args[self.mean_motion_key])
        x, _, vx, vy = state
        return jnp.stack([vx, vy, 2.0 * n * vy + 3.0 * n**2 * x, -2.0 * n * vx])


def relative_motion_field(t: Scalar, state: Float[Array, " 4"], args: PyTree) -> Float[Array, " 4"]:
    """The nonlinear (two-body) in-plane equations of relative motion in Hill's frame.

    For a circular reference orbit of radius a and mean motion n (μ = n² a³), with ρ the
    distance of the target from the Earth's centre, ρ² = (a + x)² + y²,

        ẍ = 2n ẏ + n² (a + x) (1 − (a/ρ)³),    ÿ = −2n ẋ + n² y (1 − (a/ρ)³).

    Linearised in (x, y)/a these are the Clohessy–Wiltshire equations. 1 − (a/ρ)³ is
    evaluated as −expm1(−1.5 log1p(u)), u = (ρ² − a²)/a², so that the small difference of
    two large accelerations loses no digits.

    **Arguments:**

    - `t`: the time (unused: the equations are autonomous).
    - `state`: (x, y, ẋ, ẏ) (m, m/s), shape `(4,)`.
    - `args`: holds `"mean_motion"` (n, rad/s) and `"orbit_radius"` (a, m).

    **Returns:**

    (ẋ, ẏ, ẍ, ÿ), shape `(4,)`.
    """
    del t
    n = jnp.asarray(args["mean_motion"])
    a = jnp.asarray(args["orbit_radius"])
    x, y, vx, vy = state
    u = 2.0 * x / a + (x**2 + y**2) / a**2
    factor = -jnp.expm1(-1.5 * jnp.log1p(u))
    ax = 2.0 * n * vy + n**2 * (a + x) * factor
    ay = -2.0 * n * vx + n**2 * y * factor
    return jnp.stack([vx, vy, ax, ay])


class TumblingTarget(AbstractTarget):
    """A target orientation turning at a constant rate, ψ_t(t) = ψ₀ + ω t.

    A rigid body spinning about the normal to the orbital plane, ω measured in the frame
    the robot's angles are measured in (Hill's frame for an orbital target: an inertial
    spin rate ω_i is ω = ω_i − n there). `velocity` is ω and `acceleration` zero, exactly.

    Returns a vector of length 1, for use as the orientation of a
    [`dockhomotopy.PoseTarget`][]. The docking condition matches θ₃(t_f) = ψ_t(t_f) as
    real numbers, not modulo 2π: to dock on another turn, give ψ₀ + 2πk.

    Both ψ₀ and ω are read from `args`, so a sweep over ω compiles once.

    **Fields:**

    - `angle_key`: the key of ψ₀ (rad, scalar) in `args`.
    - `rate_key`: the key of ω (rad/s, scalar) in `args`.
    """

    angle_key: str = eqx.field(static=True, default="psi0")
    rate_key: str = eqx.field(static=True, default="omega")

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " 1"]:
        """ψ_t(t) = ψ₀ + ω t, shape `(1,)`."""
        psi0, omega = jnp.asarray(args[self.angle_key]), jnp.asarray(args[self.rate_key])
        return jnp.reshape(psi0 + omega * t, (1,))

    def velocity(self, t: Scalar, args: PyTree) -> Float[Array, " 1"]:
        """ω, shape `(1,)`."""
        return jnp.reshape(jnp.asarray(args[self.rate_key]) + 0.0 * t, (1,))

    def acceleration(self, t: Scalar, args: PyTree) -> Float[Array, " 1"]:
        """0, shape `(1,)`."""
        return jnp.reshape(0.0 * jnp.asarray(args[self.rate_key]) * t, (1,))


class PoseTarget(AbstractTarget):
    """A pose (position, orientation) made of two targets: r_t = (R_t, Θ_t) (eq. 1).

    `__call__`, `velocity` and `acceleration` concatenate those of the two parts, so each
    keeps its own exact derivatives.

    **Fields:**

    - `position`: the target giving R_t(t) (e.g. a [`dockhomotopy.ClohessyWiltshireTarget`][]).
    - `orientation`: the target giving Θ_t(t) (e.g. a [`dockhomotopy.TumblingTarget`][]).
    """

    position: AbstractTarget
    orientation: AbstractTarget

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        """(R_t(t), Θ_t(t)), the two parts' vectors end to end."""
        return jnp.concatenate([self.position(t, args), self.orientation(t, args)])

    def velocity(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        return jnp.concatenate(
            [self.position.velocity(t, args), self.orientation.velocity(t, args)]
        )

    def acceleration(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        return jnp.concatenate(
            [self.position.acceleration(t, args), self.orientation.acceleration(t, args)]
        )


class ODETarget(AbstractTarget):
    """A target whose motion is the solution of its own ODE, integrated by diffrax.

    The state y(t), a vector of shape `(k,)`, solves ẏ = f(t, y, args) from y(0) =
    `args[initial_key]`; the target is r_t(t) = y(t)[outputs] (all of y by default). Each
    evaluation integrates from 0 to t over the normalised time s = τ/t ∈ [0, 1] (so t may be
    zero or negative, as a homotopy curve may ask), with an adaptive step under tolerances
    `rtol`, `atol`.

    Derivatives in t come from the ODE itself, not from differentiating the integrator:
    ẏ(t) = f(t, y(t)), so ṙ_t and r̈_t (and any higher derivative the tracker's Jacobian
    asks for) are exact given y(t). Derivatives in `args` (in y(0) or the field's
    parameters) are forward-mode sensitivities of the integration; reverse mode in `args`
    is not supported. A failed integration (step budget spent) gives NaN, which the
    residuals report as a failed evaluation.

    **Fields:**

    - `vector_field`: `f(t, y, args) -> dy/dt`, a JAX function of a scalar t and a `(k,)`
        array y returning a `(k,)` array (e.g. [`dockhomotopy.relative_motion_field`][]).
    - `outputs`: the indices of y that make r_t; default all of them.
    - `initial_key`: the key of y(0) in `args`.
    - `solver`: a diffrax solver; default `diffrax.Tsit5()`.
    - `rtol`, `atol`: the tolerances of the PID step-size controller (default 1e-12).
    - `max_steps`: the step budget of one integration.
    """

    vector_field: Callable[[Scalar, Float[Array, " k"], PyTree], Float[Array, " k"]]
    outputs: tuple[int, ...] | None = eqx.field(
        static=True, default=None, converter=lambda x: None if x is None else tuple(map(int, x))
    )
    initial_key: str = eqx.field(static=True, default="target_state")
    solver: diffrax.AbstractSolver = diffrax.Tsit5()
    rtol: float = eqx.field(static=True, default=1e-12)
    atol: float = eqx.field(static=True, default=1e-12)
    max_steps: int = eqx.field(static=True, default=4096)

    def __check_init__(self):
        if not callable(self.vector_field):
            raise TypeError(f"ODETarget: vector_field must be callable, got {self.vector_field!r}")
        if not (self.rtol > 0 and self.atol > 0):
            raise ValueError(f"ODETarget: rtol and atol must be > 0, got {self.rtol}, {self.atol}")

    def state(self, t: Scalar, args: PyTree) -> Float[Array, " k"]:
        """y(t), the ODE's solution at time t.

        **Arguments:**

        - `t`: the time (s); any real number.
        - `args`: holds y(0) under `initial_key`, and the field's parameters.

        **Returns:**

        y(t), the shape of y(0); NaN where the integration failed.
        """
        return _ode_state(self, jnp.asarray(t, jnp.float64), args)

    def __call__(self, t: Scalar, args: PyTree) -> Float[Array, " r"]:
        """r_t(t) = y(t)[outputs]."""
        y = self.state(t, args)
        return y if self.outputs is None else jnp.stack([y[i] for i in self.outputs])

    def _integrate(self, t, args):
        y0 = jnp.asarray(args[self.initial_key], jnp.float64)

        def field(s, y, t_):
            return t_ * self.vector_field(s * t_, y, args)

        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(field),
            self.solver,
            t0=0.0,
            t1=1.0,
            dt0=None,
            y0=y0,
            args=t,
            saveat=diffrax.SaveAt(t1=True),
            stepsize_controller=diffrax.PIDController(rtol=self.rtol, atol=self.atol),
            adjoint=diffrax.ForwardMode(),
            max_steps=self.max_steps,
            throw=False,
        )
        ok = sol.result == diffrax.RESULTS.successful
        return jnp.where(ok, sol.ys[-1], jnp.nan)


@eqx.filter_custom_jvp
def _ode_state(target: ODETarget, t, args):
    return target._integrate(t, args)


@_ode_state.def_jvp
def _ode_state_jvp(primals, tangents):
    target, t, args = primals
    t_target, t_t, t_args = tangents
    if any(jax.tree_util.tree_leaves(x) for x in (t_target, t_args)):
        # Sensitivities in y(0) or the field's parameters: forward mode through the solve.
        return eqx.filter_jvp(lambda tg, t_, a: tg._integrate(t_, a), primals, tangents)
    y = _ode_state(target, t, args)
    if t_t is None:
        return y, jnp.zeros_like(y)
    # ẏ = f(t, y(t)): calling _ode_state again inside makes higher derivatives exact too.
    return y, target.vector_field(t, y, args) * t_t
