"""Workarounds for XLA's CPU backend, in one place: the compiler options of the package's
programs (`jit`), and values computed once (`materialise`).

**Compiler options.** Every program this package compiles (the tracker's, the checks',
the verification's) is compiled with `xla_cpu_use_fusion_emitters=False`: XLA's CPU backend
then writes its fused kernels with its older loop emitters instead of the newer MLIR
fusion emitters. Measured on this project's 2-core CPU with JAX 0.10.2, that cuts the
compilation of the tracker by about a quarter to a third (a one-unknown `track`: 12-13 to
8 CPU-s; a first 16-anchor `solve` of Example 1: 45 to 35 CPU-s, of Example 3: 75 to 51),
and runs as fast once compiled. The values are those of another correct rounding, not
bitwise the old ones: on 16 anchors, Example 1's roots, codes and counts were bitwise
unchanged; Example 3's codes were the same, its roots moved by up to 2.4e-12 (its residuals
are about 1e-13) and one path of 16 took one step more. Every process compiles the same way,
so results stay bitwise reproducible.

What this does to the user's process: nothing global. It is a per-program option (`jax.jit(..., compiler_options=)`); `XLA_FLAGS` and the user's own
programs are left alone, and a tracker called inside the user's own `jax.jit` is compiled
with that program's options. It is not used where the user has a say already (an
`xla_cpu_use_fusion_emitters` in `XLA_FLAGS`), where `DOCKHOMOTOPY_XLA_OPTIONS=0` (or off,
false, no), or where the installed XLA does not know the option (checked once, by compiling
a one-line program at the package's first compilation).

**Values computed once.** XLA fuses elementwise work into the kernels that consume it. Where
a consumer is larger than its producer (a per-lane flag broadcast over every field of the
tracker's state, a cosine broadcast over the directions of a Jacobian), the producer is
evaluated again for every element of the consumer, and XLA does not count that as a reason
to stop fusing (`jax.lax.optimization_barrier` does not survive to its fusion pass either).
A matrix product is never fused that way: its output is a buffer that later kernels read.
`materialise` routes values through a product with the identity, which XLA keeps, so they
are computed once. Measured on this project's 2-core CPU for Example 1 (1024 paths, one
core): cos/sin of the link angles through it made the residual's Jacobian about 2x cheaper;
the tracker's per-lane decision flags through it made a whole run about 6% faster.
"""

import functools
import os
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array


def materialise(*xs: Array) -> tuple[Array, ...]:
    """`xs`, unchanged, each evaluated once (see the module docstring).

    **Arguments:**

    - `xs`: arrays of one shape, booleans or floats.

    **Returns:**

    A tuple of arrays equal to `xs`, with their dtypes. Each output entry is
    1 · x + 0 · (the other inputs at that position), so it is exact wherever those are
    finite; a non-finite entry makes the others at its position NaN. Booleans are safe
    always; floats should be finite, or non-finite only together (cos θ and sin θ).
    """
    dtype = jnp.result_type(float)
    rows = [jnp.asarray(x, dtype) for x in xs]
    # Two rows at least: XLA rewrites a product over a dimension of size 1 as a multiply.
    rows = rows + [jnp.zeros_like(rows[0])] * (len(rows) == 1)
    stacked = jnp.stack(rows)
    flat = jnp.eye(len(rows), dtype=dtype) @ jnp.reshape(stacked, (len(rows), -1))
    out = jnp.reshape(flat, stacked.shape)
    return tuple(
        o > 0.5 if jnp.asarray(x).dtype == jnp.bool_ else o.astype(jnp.asarray(x).dtype)
        for o, x in zip(out, xs)
    )


OPTIONS_ENV = "DOCKHOMOTOPY_XLA_OPTIONS"
"""The switch: `DOCKHOMOTOPY_XLA_OPTIONS=0` (or off, false, no) compiles the package's
programs with XLA's defaults."""

_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


@functools.cache
def compiler_options() -> dict:
    """The XLA compiler options of the package's programs (see the module docstring): a
    dict for `jax.jit(..., compiler_options=)`, empty where they are switched off, set by
    the user in `XLA_FLAGS`, or unknown to the installed XLA. Decided once per process."""
    if os.environ.get(OPTIONS_ENV, "").strip().lower() in ("0", "off", "false", "no"):
        return {}
    flags = os.environ.get("XLA_FLAGS", "")
    if any(name in flags for name in _OPTIONS):
        return {}
    try:
        jax.jit(lambda x: x + 1, compiler_options=_OPTIONS).lower(0.0).compile()
    except Exception:  # an XLA without the option: its defaults
        return {}
    return dict(_OPTIONS)


class _Jit:
    # `eqx.filter_jit(fun)` with `compiler_options()`, made at the first call, so that
    # importing the package initialises no JAX backend.
    def __init__(self, fun: Callable):
        functools.update_wrapper(self, fun)
        self._fun = fun
        self._jitted = None

    def __call__(self, *args, **kwargs):
        if self._jitted is None:
            self._jitted = eqx.filter_jit(self._fun, compiler_options=compiler_options())
        return self._jitted(*args, **kwargs)


def jit(fun: Callable) -> Callable:
    """`eqx.filter_jit(fun)`, compiled with the package's `compiler_options()`.

    **Arguments:**

    - `fun`: a function of PyTrees, as for `eqx.filter_jit`.

    **Returns:**

    A callable with `fun`'s signature and name; every array argument is traced, every other
    leaf is static, as with `eqx.filter_jit`.
    """
    return _Jit(fun)
