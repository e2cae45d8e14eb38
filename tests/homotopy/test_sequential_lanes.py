"""Lanes one after another: `_sequential`, `NormalFlow(lanes=...)` and a map's
`tracking_lanes`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy._batch import pool_lanes
from dockhomotopy._homotopy._maps import declared_lanes
from dockhomotopy._sequential import lane_by_lane, map_lanes
from tests.helpers import brown


def _counted(calls):
    # sin(a) * b, and a count of the lanes actually computed.
    def fn(x):
        jax.debug.callback(lambda v: calls.append(np.asarray(v)), x["a"])
        return {"s": jnp.sin(x["a"]) * x["b"], "n": jnp.sum(x["a"])}

    return fn


def test_map_lanes_is_vmap_and_computes_a_repeated_lane_once():
    calls = []
    fn = _counted(calls)
    nan = jnp.nan
    a = jnp.array([[1.0, 2.0], [1.0, 2.0], [3.0, nan], [3.0, nan], [-0.0, 1.0], [0.0, 1.0]])
    b = jnp.array([1.0, 1.0, 2.0, 2.0, 1.0, 1.0])
    got = jax.jit(lambda a, b: map_lanes(fn, {"a": a, "b": b}))(a, b)
    jax.effects_barrier()
    # Lane 1 repeats lane 0, lane 3 lane 2 (NaNs compare bitwise); -0.0 is not 0.0.
    assert len(calls) == 4
    want = jax.vmap(fn)({"a": a, "b": b})
    for key in ("s", "n"):
        np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(want[key]))


def test_lane_by_lane_under_vmap_and_derivatives():
    calls = []

    def fn(x, scale):
        jax.debug.callback(lambda v: calls.append(np.asarray(v)), x)
        return scale * jnp.sin(x) ** 2

    f = lambda x: lane_by_lane(fn, x, 3.0)  # noqa: E731
    x = jnp.array([[0.1, 0.2], [0.1, 0.2], [0.7, -0.4]])
    got = jax.jit(jax.vmap(f))(x)
    jax.effects_barrier()
    assert len(calls) == 2  # one by one, the repeated lane once
    np.testing.assert_allclose(got, 3.0 * jnp.sin(x) ** 2, rtol=1e-15)
    nested = jax.jit(jax.vmap(jax.vmap(f)))(jnp.stack([x, -x]))
    np.testing.assert_allclose(nested[1], 3.0 * jnp.sin(-x) ** 2, rtol=1e-15)
    # Differentiating through it (the JVP's tangents batched as usual) is correct.
    jac = jax.jit(jax.vmap(jax.jacfwd(f)))(x)
    want = jax.vmap(lambda v: jnp.diag(6.0 * jnp.sin(v) * jnp.cos(v)))(x)
    np.testing.assert_allclose(jac, want, rtol=1e-14, atol=1e-15)


def _declaring(lanes):
    def fn(w, args):
        return brown(w, args)

    fn.tracking_lanes = lanes
    return fn


def test_pool_lanes_follow_the_tracker_then_the_map():
    plain = dh.FixedPointHomotopy(brown)
    asks = dh.FixedPointHomotopy(_declaring("sequential"))
    assert pool_lanes(dh.NormalFlow(), plain) == "vectorised"
    assert pool_lanes(dh.NormalFlow(), asks) == "sequential"
    assert pool_lanes(dh.NormalFlow(lanes="vectorised"), asks) == "vectorised"
    assert pool_lanes(dh.NormalFlow(lanes="sequential"), plain) == "sequential"
    with pytest.raises(ValueError, match="`lanes` must be one of"):
        dh.NormalFlow(lanes="serial")
    with pytest.raises(ValueError, match="`tracking_lanes` must be 'vectorised' or 'sequential'"):
        dh.track_batch(_declaring("fast"), jnp.zeros((2, 5)))


def test_problems_declare_their_lanes():
    on_cpu = jax.default_backend() == "cpu"
    kind2, _ = dh.weighted_example(kind=2)  # adaptive, second-order flow derivatives
    assert kind2.tracking_lanes == ("sequential" if on_cpu else "vectorised")
    assert kind2.for_tracking().tracking_lanes == kind2.tracking_lanes
    assert dh.weighted_example(kind=1)[0].tracking_lanes == "vectorised"  # the flow alone
    assert dh.example3()[0].tracking_lanes == "vectorised"  # fixed steps
    assert declared_lanes(kind2.residual) == kind2.tracking_lanes


def test_sequential_pools_give_the_same_paths_and_skip_stopped_slots():
    # Brown n = 5 from 12 anchors (padded to 16 lanes), in pools of 8 slots: one by one
    # the paths take the same steps to the same roots, and a slot whose path has ended
    # evaluates nothing, where side by side it takes every step the pool takes.
    anchors = np.asarray(jax.random.uniform(jax.random.PRNGKey(3), (12, 5), minval=-1.0))
    calls = {"vectorised": [], "sequential": []}
    out = {}
    for lanes, seen in calls.items():

        def counted(w, args, seen=seen):
            jax.debug.callback(lambda v: seen.append(1), w[0])
            return brown(w, args)

        solver = dh.NormalFlow(lanes=lanes)
        out[lanes] = dh.track_batch(counted, anchors, solver=solver, width=8, chunk=3, threads=1)
        jax.effects_barrier()
    seq, vec = out["sequential"], out["vectorised"]
    assert list(seq.result_names()) == list(vec.result_names())
    assert list(seq.result_names()).count("successful") >= 10
    np.testing.assert_allclose(np.asarray(seq.value), np.asarray(vec.value), rtol=0, atol=1e-12)
    num_jac = [np.asarray(r.stats["num_jac"]) for r in (seq, vec)]
    np.testing.assert_array_equal(*num_jac)
    assert len(calls["sequential"]) < len(calls["vectorised"])
