"""Shared comparisons for the tests."""

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

# The xdist group (`--dist loadgroup`) of the tests that track Example 3 as `reproduce
# --quick --anchors 8` does (tests/test_cli.py, tests/test_problem2.py, notebook 04): on one
# worker, one after the other, they compile its programs once and then read them from the
# persistent compile cache, where on two workers at once both would compile them.
EXAMPLE3_PROGRAMS = "example3_programs"

# The same for the orbital and free-floating examples at 8 anchors: notebook 05, the
# module fixtures of tests/test_orbital.py and tests/test_free_floating.py (and every test
# that uses them), and the command's `solve --example orbital / free-floating` tests.
ORBITAL_PROGRAMS = "orbital_programs"

# Brown's function n = 50 with HOMPACK's tolerances: the estimated-convergence test's
# "step" run and the HOMPACK comparison track it with the same solver, so on one worker
# the second finds the first's compiled program.
BROWN50_PROGRAMS = "brown50_programs"

# The output schema the docs publish (docs/schema.json).
OUTPUT_SCHEMA = Path(__file__).resolve().parents[1] / "docs" / "schema.json"


def validate_output(payload, kind):
    """Checks a JSON output against the published schema's definition `kind` ("report",
    "sweep_table" or "reproduce_results"); raises `jsonschema.ValidationError` if it fails."""
    import jsonschema

    schema = json.loads(OUTPUT_SCHEMA.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    sub = {"$schema": schema["$schema"], "$defs": schema["$defs"], "$ref": f"#/$defs/{kind}"}
    jsonschema.Draft202012Validator(sub).validate(payload)


def central_difference_jacobian(fn, x, eps=1e-6):
    """Jacobian of fn at x by central differences, column by column (float64)."""
    x = np.asarray(x, dtype=np.float64)
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append(
            (np.asarray(fn(jnp.asarray(x + e))) - np.asarray(fn(jnp.asarray(x - e)))) / (2 * eps)
        )
    return np.stack(cols, axis=-1)


def assert_trees_close(a, b, rtol=1e-12, atol=1e-12):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb, f"tree structures differ: {ta} vs {tb}"
    for x, y in zip(la, lb):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)


def brown(x, args=None):
    """Brown's almost-linear function: F1 = prod(x) - 1, Fk = xk + sum(x) - (n + 1)."""
    n = x.shape[0]
    first = jnp.prod(x) - 1.0
    rest = x[1:] + jnp.sum(x) - (n + 1)
    return jnp.concatenate([first[None], rest])
