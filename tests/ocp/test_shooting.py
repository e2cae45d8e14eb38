"""The Euler–Lagrange equations and the shooting integration."""

import diffrax
import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

from dockhomotopy._ocp import (
    EulerLagrange,
    FunctionLagrangian,
    Shooting,
    SquaredSpeed,
    WeightedSpeed,
)

jax.config.update("jax_enable_x64", True)

C0 = jnp.array([0.3, -0.2, 0.1, 0.5, -0.4])
V = jnp.array([0.7, -1.1, 0.4, 0.9, -0.6])


@pytest.fixture(scope="module")
def flow():
    shooting = Shooting()
    return jax.jit(
        lambda lag, c0, v, t_f: shooting.flow(EulerLagrange(lag), c0, v, t_f, None),
        static_argnums=0,
    )


@pytest.mark.parametrize("t_f", [2.3, 0.4, -1.7])
def test_straight_line_closed_form(flow, t_f):
    # φ = q̇ᵀq̇: q(t) = C₀ + v t, q̇ = v, cost |v|² t_f, for any sign of t_f.
    q_f, qdot_f, cost, ok = flow(SquaredSpeed(), C0, V, t_f)
    assert bool(ok)
    np.testing.assert_allclose(q_f, C0 + V * t_f, rtol=0, atol=1e-13)
    np.testing.assert_allclose(qdot_f, V, rtol=0, atol=1e-13)
    np.testing.assert_allclose(cost, jnp.dot(V, V) * t_f, rtol=1e-13)


def test_straight_line_takes_one_step():
    shooting = Shooting()
    _, ok, num_steps = shooting._solve(
        EulerLagrange(SquaredSpeed()), C0, V, 2.0, None, diffrax.SaveAt(t1=True)
    )
    assert bool(ok) and int(num_steps) == 1


def test_weighted_conserves_phi(flow):
    # φ = q̇ᵀM(q)q̇ is homogeneous of degree 2 in q̇ with no explicit time: φ is constant
    # along extremals, so the cost is φ(C₀, v) t_f, while the path is curved.
    lag = WeightedSpeed()
    q_f, qdot_f, cost, ok = flow(lag, C0, V, 1.9)
    assert bool(ok)
    phi0 = lag(C0, V, None)
    np.testing.assert_allclose(lag(q_f, qdot_f, None), phi0, rtol=1e-8)
    np.testing.assert_allclose(cost, phi0 * 1.9, rtol=1e-8)
    assert np.max(np.abs(q_f - (C0 + V * 1.9))) > 1e-2


def test_closed_form_accelerations_match_autodiff():
    for lag in (SquaredSpeed(), WeightedSpeed()):
        el = EulerLagrange(lag)
        general = el.general_acceleration(C0, V, None)
        np.testing.assert_allclose(el.acceleration(C0, V, None), general, rtol=1e-12, atol=1e-14)
    # A function Lagrangian has no closed form and takes the autodiff route.
    fn = FunctionLagrangian(lambda q, qd, args: qd @ qd + jnp.sin(q[2]) * qd[2] ** 2)
    acc = EulerLagrange(fn).acceleration(C0, V, None)
    # Hand derivation: (2 + 2 sin θ) θ̈ = −cos θ θ̇² for the third coordinate, 0 elsewhere.
    expected = -jnp.cos(C0[2]) * V[2] ** 2 / (2 + 2 * jnp.sin(C0[2]))
    np.testing.assert_allclose(acc[2], expected, rtol=1e-12)
    np.testing.assert_allclose(acc[jnp.array([0, 1, 3, 4])], 0.0, atol=1e-14)


def test_failed_solve_is_nan_not_error():
    shooting = Shooting(max_steps=2)
    q_f, qdot_f, cost, ok = shooting.flow(EulerLagrange(WeightedSpeed()), C0, 3 * V, 3.0, None)
    assert not bool(ok)
    assert np.all(np.isnan(q_f)) and np.isnan(cost)


def test_jacfwd_through_flow():
    shooting = Shooting()
    el = EulerLagrange(WeightedSpeed())

    def end(z):
        q_f, qdot_f, cost, _ = shooting.flow(el, C0, z[:5], z[5], None)
        return jnp.concatenate([q_f, qdot_f, cost[None]])

    z = jnp.concatenate([V, jnp.array([1.3])])
    jac = jax.jit(jax.jacfwd(end))(z)
    eps = 1e-5
    fd = np.stack([(end(z + eps * e) - end(z - eps * e)) / (2 * eps) for e in np.eye(6)], axis=-1)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6)


def test_fixed_steps_match_diffeqsolve():
    # Fixed steps call the solver's step directly; diffeqsolve with a constant step size
    # must give the same end point (RK4 on a curved extremal, 4 and 12 steps).
    el = EulerLagrange(WeightedSpeed())
    for steps in (4, 12):
        shooting = Shooting(solver=diffrax.Tsit5(), steps=steps)
        ys, solved, _ = shooting._solve(el, C0, V, 1.3, None, diffrax.SaveAt(t1=True))
        q_f, qdot_f, cost, ok = shooting.flow(el, C0, V, 1.3, None)
        assert bool(ok) and bool(solved)
        for got, want in zip((q_f, qdot_f, cost), ys):
            np.testing.assert_allclose(got, want[-1], rtol=1e-13, atol=1e-13)
    nan = Shooting(solver=diffrax.Euler(), steps=1).flow(el, C0, V * jnp.nan, 1.0, None)
    assert not bool(nan[3]) and np.all(np.isnan(nan[0]))


def test_flow_derivatives_second_order_rule():
    # flow_derivatives' custom JVP (second derivatives formed once per point) gives the
    # derivatives plain nested forward mode gives, in (q̇(0), t_f) and, through the
    # fallback, in the problem data C₀. Three fixed Tsit5 steps keep the compile cheap; the
    # rule does not depend on how the flow is integrated.
    from dockhomotopy._ocp._shooting import _plain_flow_derivatives

    shooting = Shooting(steps=3)
    el = EulerLagrange(WeightedSpeed())

    def custom(z, c0):
        return shooting.flow_derivatives(el, c0, z[:5], z[5], None)[:2]

    def plain(z, c0):
        return _plain_flow_derivatives(shooting, el, c0, z[:5], z[5], None)[:2]

    z = jnp.concatenate([V, jnp.array([1.3])])
    got = jax.jit(jax.jacfwd(custom))(z, C0)
    want = jax.jit(jax.jacfwd(plain))(z, C0)
    for g, w in zip(got, want, strict=True):
        assert bool(jnp.all(jnp.isfinite(g)))
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
    assert float(jnp.max(jnp.abs(got[1]))) > 1e-3  # curved extremals: non-zero second derivatives
    dc0 = jnp.array([0.1, -0.2, 0.3, 0.05, -0.1])
    # The forward-mode calls return the flow itself too: it is finite, and the same.
    values, got = jax.jit(lambda c: jax.jvp(lambda c_: custom(z, c_), (c,), (dc0,)))(C0)
    plain_values, want = jax.jit(lambda c: jax.jvp(lambda c_: plain(z, c_), (c,), (dc0,)))(C0)
    for x, y in zip(values, plain_values, strict=True):
        assert bool(jnp.all(jnp.isfinite(x)))
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)


def test_variational_derivatives_of_an_adaptive_solve():
    # An adaptive solve's first and second derivatives in z = (q̇(0), t_f) come from the
    # variational equations integrated alongside the flow, on the flow's own steps: those
    # of forward mode through the solve (which also differentiates the choice of steps) to
    # rounding, the values the flow's own. A failed solve: NaN values, zero derivatives.
    from dockhomotopy._ocp._shooting import (
        _FlowNorm,
        _plain_flow,
        _second_order,
        _variational_field,
        _variational_start,
    )

    shooting = Shooting(rtol=1e-8, atol=1e-8)
    el = EulerLagrange(WeightedSpeed())
    z = jnp.concatenate([3 * V, jnp.array([1.7])])

    def end(z_):
        q_f, qdot_f, cost, _ = _plain_flow(shooting, el, C0, z_[:5], z_[5], None)
        return jnp.concatenate([q_f, qdot_f, cost[None]])

    def nested(z_):
        jac = jax.jacfwd(end)
        return end(z_), jac(z_), jax.jacfwd(jac)(z_)

    y_f, jac, second, ok = jax.jit(lambda z_: _second_order(shooting, el, C0, z_, None))(z)
    want = jax.jit(nested)(z)
    assert bool(ok)
    np.testing.assert_allclose(y_f, want[0], rtol=1e-14, atol=1e-14)
    for got, expected in ((jac, want[1]), (second, want[2])):
        scale = float(jnp.max(jnp.abs(expected)))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-10 * scale)
    assert float(jnp.max(jnp.abs(second))) > 1e-2  # curved extremals

    # The same steps as the flow alone.
    flow_steps = shooting._solve(el, C0, z[:5], z[5], None, diffrax.SaveAt(t1=True))[2]
    saveat = diffrax.SaveAt(t1=True)
    start = _variational_start(C0, z, 1)
    variational = shooting._diffeqsolve(
        el, start, z[5], None, saveat, _variational_field, _FlowNorm(5)
    )
    assert int(flow_steps) > 20 and int(variational[2]) == int(flow_steps)

    bad = jax.jit(lambda z_: _second_order(shooting, el, C0, z_, None))(z.at[0].set(jnp.nan))
    assert not bool(bad[3]) and bool(jnp.all(jnp.isnan(bad[0])))
    assert not bool(jnp.any(bad[1])) and not bool(jnp.any(bad[2]))


def test_for_tracking_loosens_an_adaptive_solve_only():
    cheap = Shooting().for_tracking()
    assert (cheap.rtol, cheap.atol, cheap.tracking_tol) == (1e-7, 1e-7, None)
    assert cheap.for_tracking() is cheap
    for same in (
        Shooting.straight_lines(),  # fixed steps: no error control to loosen
        Shooting(steps=16),
        Shooting(tracking_tol=None),
        Shooting(rtol=1e-6, atol=1e-6),  # already looser than 1e-7
    ):
        assert same.for_tracking() is same
    looser = Shooting(rtol=1e-9, atol=1e-12, tracking_tol=1e-8).for_tracking()
    assert (looser.rtol, looser.atol) == (1e-8, 1e-8)
    for bad in (0.0, -1e-7, 1.0, float("nan"), True, "1e-7"):
        with pytest.raises(ValueError, match="`tracking_tol` must be None or a number in"):
            Shooting(tracking_tol=bad)


def test_tracked_flow_is_near_the_accurate_one_and_not_the_same():
    el = EulerLagrange(WeightedSpeed())
    accurate = Shooting()
    cheap = accurate.for_tracking()
    for qdot0, t_f in ((V, 1.3), (3 * V, 2.0)):
        want = accurate.flow(el, C0, qdot0, t_f, None)
        got = cheap.flow(el, C0, qdot0, t_f, None)
        assert bool(got[3])
        for g, w in zip(got[:3], want[:3]):
            np.testing.assert_allclose(g, w, rtol=1e-5, atol=1e-5)
        assert max(float(jnp.max(jnp.abs(g - w))) for g, w in zip(got[:3], want[:3])) > 1e-13


def test_lanes_choices():
    for bad in ("serial", None, 1):
        with pytest.raises(ValueError, match="`lanes` must be one of 'auto', 'sequential'"):
            Shooting(lanes=bad)
    auto = Shooting()
    assert auto.lanes == "auto"
    on_cpu = jax.default_backend() == "cpu"
    # Auto: the second derivatives lane by lane on a CPU, the flow and its first
    # derivatives side by side.
    assert auto.sequential(2) is on_cpu and auto.sequential() is on_cpu
    assert auto.sequential(1) is False and auto.sequential(0) is False
    assert Shooting(lanes="sequential").sequential(0) is True
    assert Shooting(lanes="vectorised").sequential() is False
    assert Shooting(steps=4, lanes="sequential").sequential() is False  # fixed steps
    assert Shooting().for_tracking().lanes == "auto"
    assert Shooting(lanes="vectorised").for_tracking().lanes == "vectorised"


def _scans_of_length(jaxpr, length: int) -> int:
    # How many `scan`s of this trip count the jaxpr holds, sub-jaxprs included.
    count = 0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "scan" and eqn.params["length"] == length:
            count += 1
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            count += _scans_of_length(sub, length)
    return count


def test_sequential_lanes_agree_with_vectorised_and_with_each_lane_alone():
    # Three lanes that take different numbers of adaptive steps. Sequential lanes are
    # integrated one by one (a scan over the 3 lanes in the program), each as it is alone;
    # vectorised ones side by side. Values, first and second derivatives agree.
    el = EulerLagrange(WeightedSpeed())
    qdot0 = jnp.stack([V, 3 * V, -2 * V])
    t_f = jnp.array([0.6, 1.3, 2.1])

    def derivatives(shooting):
        def one(v, t):
            y_f, jac, ok = shooting.flow_derivatives(el, C0, v, t, None)
            z = jnp.concatenate([v, t[None]])
            second = jax.jacfwd(
                lambda z_: shooting.flow_derivatives(el, C0, z_[:5], z_[5], None)[1]
            )(z)
            return y_f, jac, second, ok

        return jax.vmap(one)

    seq, vec = Shooting(lanes="sequential"), Shooting(lanes="vectorised")
    jaxpr = jax.make_jaxpr(derivatives(seq))(qdot0, t_f).jaxpr
    assert _scans_of_length(jaxpr, 3) >= 1
    assert _scans_of_length(jax.make_jaxpr(derivatives(vec))(qdot0, t_f).jaxpr, 3) == 0
    got = jax.jit(derivatives(seq))(qdot0, t_f)
    want = jax.jit(derivatives(vec))(qdot0, t_f)
    assert bool(jnp.all(got[3]))
    for g, w in zip(got[:3], want[:3], strict=True):
        assert bool(jnp.all(jnp.isfinite(g)))
        np.testing.assert_allclose(g, w, rtol=1e-10, atol=1e-10)
    assert float(jnp.max(jnp.abs(got[2]))) > 1e-3  # curved: non-zero second derivatives
    alone = jax.jit(lambda v, t: seq.flow_derivatives(el, C0, v, t, None)[:2])
    for i in range(3):
        for g, w in zip(got[:2], alone(qdot0[i], t_f[i]), strict=True):
            np.testing.assert_allclose(g[i], w, rtol=1e-13, atol=1e-13)

    # The flow alone, and its Jacobian, lane by lane: the same.
    def flow_jac(shooting):
        def end(z):
            return jnp.concatenate(shooting.flow(el, C0, z[:5], z[5], None)[:2])

        return jax.jit(jax.vmap(jax.jacfwd(end)))

    z = jnp.concatenate([qdot0, t_f[:, None]], axis=1)
    np.testing.assert_allclose(flow_jac(seq)(z), flow_jac(vec)(z), rtol=1e-10, atol=1e-10)


def test_non_finite_point_fails_alone():
    # A NaN lane is integrated from zeros over t_f = 0 (one step) and reported failed; an
    # adaptive solve of the NaN itself would reject steps until max_steps. Its neighbours
    # in the batch are untouched.
    el = EulerLagrange(WeightedSpeed())
    for bad in (V.at[2].set(jnp.nan), V * jnp.inf):
        _, ok, num_steps = Shooting()._solve(el, C0, bad, 1.3, None, diffrax.SaveAt(t1=True))
        assert not bool(ok) and int(num_steps) == 1
    for lanes in ("sequential", "vectorised"):
        shooting = Shooting(lanes=lanes)
        qdot0 = jnp.stack([V, V.at[2].set(jnp.nan), 2 * V])
        t_f = jnp.array([1.3, 1.3, jnp.inf])
        y_f, jac, ok = jax.jit(
            jax.vmap(lambda v, t, s=shooting: s.flow_derivatives(el, C0, v, t, None))
        )(qdot0, t_f)
        assert ok.tolist() == [True, False, False]
        assert bool(jnp.all(jnp.isnan(y_f[1:]))) and bool(jnp.all(jnp.isfinite(y_f[0])))
        want = shooting.flow_derivatives(el, C0, V, 1.3, None)
        np.testing.assert_allclose(y_f[0], want[0], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(jac[0], want[1], rtol=1e-13, atol=1e-13)
