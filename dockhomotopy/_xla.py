"""A workaround for XLA's CPU backend, in one place.

XLA fuses elementwise work into the kernels that consume it. Where a consumer is larger
than its producer (a per-lane flag broadcast over every field of the tracker's state, a
cosine broadcast over the directions of a Jacobian), the producer is evaluated again for
every element of the consumer, and XLA does not count that as a reason to stop fusing
(`jax.lax.optimization_barrier` does not survive to its fusion pass either). A matrix
product is never fused that way: its output is a buffer that later kernels read.
`materialise` routes values through a product with the identity, which XLA keeps, so they
are computed once.

Measured on this project's 2-core CPU for Example 1 (1024 paths, one core): cos/sin of the
link angles through it made the residual's Jacobian about 2x cheaper; the tracker's
per-lane decision flags through it made a whole run about 6% faster.
"""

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
