"""`dockhomotopy._xla`: the fusion barrier for XLA's CPU backend must not change values, and
the package's programs are compiled with its compiler options."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy
from dockhomotopy import _xla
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


def test_compiler_options_follow_the_switch_and_the_users_flags(monkeypatch):
    monkeypatch.delenv(_xla.OPTIONS_ENV, raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    try:
        _xla.compiler_options.cache_clear()
        assert _xla.compiler_options() == {"xla_cpu_use_fusion_emitters": False}
        for off in ("0", "off", "False", " no "):
            monkeypatch.setenv(_xla.OPTIONS_ENV, off)
            _xla.compiler_options.cache_clear()
            assert _xla.compiler_options() == {}
        monkeypatch.delenv(_xla.OPTIONS_ENV)
        monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=true")
        _xla.compiler_options.cache_clear()
        assert _xla.compiler_options() == {}
        # An XLA that does not know the option: its defaults, not an error.
        monkeypatch.delenv("XLA_FLAGS")
        monkeypatch.setattr(_xla, "_OPTIONS", {"xla_no_such_option_anywhere": False})
        _xla.compiler_options.cache_clear()
        assert _xla.compiler_options() == {}
    finally:
        _xla.compiler_options.cache_clear()


def test_the_options_reach_the_compiler(monkeypatch):
    # A wrapped function is compiled with `compiler_options()`: an option XLA does not know
    # makes its first call fail.
    monkeypatch.setattr(_xla, "compiler_options", lambda: {"xla_no_such_option_anywhere": 1})
    with pytest.raises(Exception, match="xla_no_such_option_anywhere"):
        _xla.jit(lambda x: 2 * x)(jnp.ones(3))
    monkeypatch.undo()
    doubled = _xla.jit(lambda x: 2 * x)
    np.testing.assert_array_equal(doubled(jnp.arange(3.0)), [0.0, 2.0, 4.0])
    assert doubled.__name__ == "<lambda>"


def test_every_program_of_the_package_is_compiled_through_jit():
    # `dockhomotopy._xla.jit` is the one way the package compiles (the plots, a separate
    # layer of the public API, compile their own small program with JAX's defaults).
    root = Path(dockhomotopy.__file__).parent
    offenders = [
        f"{path.relative_to(root)}:{number}"
        for path in sorted(root.rglob("*.py"))
        if path.name not in ("_xla.py", "plot.py")
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if re.search(r"(eqx\.filter_jit|jax\.jit)\b(?!`)", line.split("#")[0])
        and not line.lstrip().startswith(("-", "`"))
    ]
    assert offenders == []
