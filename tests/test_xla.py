"""`materialise`, the fusion barrier for XLA's CPU backend: it must not change values."""

import jax
import jax.numpy as jnp
import numpy as np

from dockhomotopy._xla import materialise

jax.config.update("jax_enable_x64", True)


def test_materialise_is_exact_for_finite_floats_and_booleans():
    x = jax.random.normal(jax.random.PRNGKey(0), (7, 3)) * 1e5
    y = jnp.cos(x)
    flags = x > 0
    for fn in (materialise, jax.jit(materialise), jax.vmap(materialise)):
        ox, oy, of = fn(x, y, flags)
        assert ox.dtype == x.dtype and of.dtype == jnp.bool_
        np.testing.assert_array_equal(ox, x)
        np.testing.assert_array_equal(oy, y)
        np.testing.assert_array_equal(of, flags)
    (single,) = jax.jit(materialise)(flags[0])
    np.testing.assert_array_equal(single, flags[0])


def test_materialise_spreads_nan_only_within_a_position():
    a = jnp.array([1.0, jnp.nan, 3.0])
    b = jnp.array([4.0, 5.0, 6.0])
    oa, ob = (np.asarray(o) for o in jax.jit(materialise)(a, b))
    np.testing.assert_array_equal(np.isnan(ob), [False, True, False])
    np.testing.assert_array_equal(oa[[0, 2]], [1.0, 3.0])
    np.testing.assert_array_equal(ob[[0, 2]], [4.0, 6.0])
