"""XLA's CPU backend: `materialise`, the fusion barrier, must not change values; and the
optimisation level the suite compiles at (`tests/conftest.py`) changes only rounding."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._xla import materialise

# The flag `tests/conftest.py` adds to XLA_FLAGS (before JAX starts, so not imported here).
OPT_LEVEL_FLAG = "--xla_backend_optimization_level"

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


_EXAMPLE1 = textwrap.dedent(
    """
    import sys
    import jax
    import numpy as np
    jax.config.update("jax_enable_x64", True)
    import dockhomotopy as dh

    problem, args = dh.example1(45.0)
    report = dh.solve(problem, args, num_anchors=16, key=jax.random.PRNGKey(7), classify=False)
    track = report.track
    np.savez(
        sys.argv[1],
        w=np.asarray(track.value),
        codes=np.asarray(track.result_names(), dtype=str),
        num_jac=np.asarray(track.stats["num_jac"]),
    )
    """
)


@pytest.mark.slow
def test_the_suites_optimisation_level_changes_only_rounding(tmp_path):
    # The same solve in a subprocess compiled at XLA's own default level (the suite's flag
    # removed from XLA_FLAGS) and here, at the suite's level: the same paths to rounding.
    flags = [f for f in os.environ.get("XLA_FLAGS", "").split() if OPT_LEVEL_FLAG not in f]
    env = dict(os.environ, XLA_FLAGS=" ".join(flags))
    out = tmp_path / "default_level.npz"
    run = subprocess.run(
        [sys.executable, "-c", _EXAMPLE1, str(out)],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    default = np.load(out)

    problem, args = dh.example1(45.0)
    report = dh.solve(problem, args, num_anchors=16, key=jax.random.PRNGKey(7), classify=False)
    here = report.track
    assert list(here.result_names()) == list(default["codes"])
    assert (here.result_names() == "successful").sum() >= 15
    np.testing.assert_array_equal(np.asarray(here.stats["num_jac"]), default["num_jac"])
    w = np.asarray(here.value)
    np.testing.assert_allclose(w, default["w"], rtol=1e-12, atol=1e-12)
