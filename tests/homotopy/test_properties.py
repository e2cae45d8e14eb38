"""Property-based tests (hypothesis) of the tracker's input checks and invariants.

The default profile is small: every compiled program here is reused across examples (the
unknowns' count is fixed, batches have at most 8 anchors so that they share one padded
shape, values vary through `args`). `DOCKHOMOTOPY_HYPOTHESIS=large` selects a larger
profile for a benchmark run:

    DOCKHOMOTOPY_HYPOTHESIS=large python -m pytest tests/homotopy/test_properties.py
"""

import math
import os

import hypothesis.extra.numpy as hnp
import hypothesis.strategies as st
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, example, given, settings

import dockhomotopy as dh
from dockhomotopy._homotopy._results import NAMES
from tests.helpers import brown

settings.register_profile(
    "default",
    max_examples=6,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "large", max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
PROFILE = os.environ.get("DOCKHOMOTOPY_HYPOTHESIS", "default")

RESIDUAL_TOL = dh.NormalFlow().residual_tol


def _profile():
    return settings.get_profile(PROFILE)


# -- validation ---------------------------------------------------------------------

FLOAT_FIELDS = (
    "rtol", "atol", "residual_tol", "h0", "hmin", "hmax", "bmin", "bmax", "max_turn",
    "max_norm", "rank_tol", "p",
)  # fmt: skip
INT_FIELDS = ("max_steps", "max_corrector_iters", "restarts", "record", "endgame_iters")

any_value = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**70), 2**70),
    st.booleans(),
    st.none(),
    st.just("1e-4"),
    st.floats(1e-12, 10.0).map(np.float64),
    st.integers(0, 2**40).map(np.int64),
)


def _cube_root(w, args):
    return w**3 - args


# Each accepted option value compiles a tracker of its own: fewer in the default profile.
@settings(_profile(), max_examples=4 if PROFILE == "default" else _profile().max_examples)
@given(field=st.sampled_from(FLOAT_FIELDS + INT_FIELDS), value=any_value)
def test_an_option_value_is_a_clean_error_or_a_valid_run(field, value):
    try:
        solver = dh.NormalFlow(**{field: value})
    except (ValueError, TypeError):
        return
    # Accepted: a valid run (the per-call budget bounds it, whatever the option).
    r = dh.track(_cube_root, jnp.array([0.1]), 0.5, solver=solver, options=dict(max_steps=200))
    assert r.result_names().item() in NAMES
    if bool(r.succeeded):
        assert float(r.residual) <= solver.residual_tol


DTYPES = (np.float64, np.float32, np.int64, np.int32, np.bool_, np.complex128, np.str_)


@_profile()
@given(
    shape=hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=2),
    dtype=st.sampled_from(DTYPES),
    batch=st.booleans(),
    fill=st.sampled_from([0.5, math.nan, math.inf]),
)
# A valid run (integer anchors, a batch), which a small profile's few draws may miss.
@example(shape=(2, 1), dtype=np.int64, batch=True, fill=0.5)
def test_an_anchor_of_any_shape_or_dtype_is_a_clean_error_or_a_valid_run(shape, dtype, batch, fill):
    if dtype is np.str_:
        anchors = np.full(shape, "0.5")
    else:
        with np.errstate(invalid="ignore"):
            anchors = np.full(shape, fill).astype(dtype)
    track = dh.track_batch if batch else dh.track
    try:
        r = track(_cube_root, anchors, 0.5)
    except (ValueError, TypeError):
        return
    assert np.shape(r.value) == np.shape(anchors)
    ok = np.asarray(r.succeeded)
    np.testing.assert_allclose(np.asarray(r.value)[ok], 0.5 ** (1 / 3), rtol=1e-10)


# -- invariants ---------------------------------------------------------------------

N = 4


def _brown_roots(n):
    # F_k = 0 for k >= 2 makes w_2 = ... = w_n = b, then w_1 = n + 1 - n b, and
    # prod(w) = 1 leaves n b^n - (n + 1) b^(n - 1) + 1 = 0.
    b = np.roots([n, -(n + 1)] + [0] * (n - 2) + [1])
    b = b.real[np.abs(b.imag) < 1e-12]
    return np.stack([np.concatenate([[n + 1 - n * x], np.full(n - 1, x)]) for x in b])


BROWN_ROOTS = _brown_roots(N)


def _numpy_brown(w):
    first = np.prod(w) - 1.0
    return np.concatenate([[first], w[1:] + np.sum(w) - (w.size + 1)])


anchor_batches = st.integers(1, 8).flatmap(
    lambda num: hnp.arrays(
        np.float64, (num, N), elements=st.floats(-1.0, 1.0, allow_subnormal=False)
    )
)


@_profile()
@given(anchors=anchor_batches, width=st.integers(1, 8), seed=st.integers(0, 2**32 - 1))
def test_brown_batch_equals_single_lane_by_lane_and_successes_are_verified_roots(
    anchors, width, seed
):
    # The batch, the batch in another order and pool width, and lane 0 alone: the same
    # codes, bitwise the same values, the same Jacobian counts.
    num = anchors.shape[0]
    batch = dh.track_batch(brown, anchors, chunk=2)
    order = np.random.default_rng(seed).permutation(num)
    shuffled = dh.track_batch(brown, anchors[order], width=width, chunk=2)
    codes = np.asarray(batch.result_names())
    np.testing.assert_array_equal(np.asarray(shuffled.result_names()), codes[order])
    np.testing.assert_array_equal(np.asarray(shuffled.value), np.asarray(batch.value)[order])
    np.testing.assert_array_equal(
        np.asarray(shuffled.stats["num_jac"]), np.asarray(batch.stats["num_jac"])[order]
    )
    alone = dh.track(brown, anchors[0])
    assert alone.result_names().item() == codes[0]
    np.testing.assert_array_equal(np.asarray(alone.value), np.asarray(batch.value[0]))
    # A success has a fresh residual (here NumPy's) within the tolerance, at alpha = 1.
    for i in np.flatnonzero(np.asarray(batch.succeeded)):
        assert np.linalg.norm(_numpy_brown(np.asarray(batch.value[i]))) <= RESIDUAL_TOL
        assert float(batch.residual[i]) <= RESIDUAL_TOL
        assert float(batch.alpha[i]) == 1.0
        # ... and is a member of Brown's root set.
        distance = np.min(np.linalg.norm(BROWN_ROOTS - np.asarray(batch.value[i]), axis=1))
        assert distance <= 1e-9
