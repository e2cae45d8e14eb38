"""Checks on a tracker's options, made once when it is built (outside jit)."""

from __future__ import annotations

import math
import os

import equinox as eqx
import numpy as np

# The counters inside the compiled loop are int32: an integer option must fit one.
INT32_MAX = 2**31 - 1
# The most points `record` may keep per path: each costs (n + 2) * 8 bytes, per path, and a
# batch keeps every path's buffer (at n = 9, 10^6 points are 88 MB a path).
MAX_RECORD = 10**6


def _plain_number(value):
    # NumPy scalars become Python numbers. Equinox takes a NumPy scalar for an array, so
    # under jit it would be traced, and these options size buffers and loops.
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def number(default):
    """A numeric option: a field whose NumPy scalars become Python numbers."""
    return eqx.field(default=default, converter=_plain_number)


def check_positive(owner: str, **values) -> None:
    """Each value must be a finite real number > 0 (not a bool)."""
    for name, value in values.items():
        real = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not (real and math.isfinite(value) and value > 0):
            raise ValueError(f"{owner}: `{name}` must be a finite number > 0, got {value!r}")


def check_integer(owner: str, name: str, value, low: int, high: int = INT32_MAX) -> None:
    """`value` must be a Python integer (not a bool) in [low, high]."""
    integer = isinstance(value, int) and not isinstance(value, bool)
    if not (integer and low <= value <= high):
        raise ValueError(f"{owner}: `{name}` must be an integer in [{low}, {high}], got {value!r}")


def check_record(owner: str, record) -> None:
    """`record` points per path: an integer in [0, MAX_RECORD], with a message on memory."""
    if isinstance(record, int) and not isinstance(record, bool) and record > MAX_RECORD:
        raise ValueError(
            f"{owner}: `record={record}` would keep at least {record * 24 / 1e9:.3g} GB of "
            f"curve per path ((n + 2) * 8 bytes a point); at most {MAX_RECORD} points are "
            "allowed"
        )
    check_integer(owner, "record", record, 0, MAX_RECORD)


def count_from_env(name: str, least: int) -> int | None:
    """The environment variable `name` as an integer >= `least`; None where it is unset or
    blank; a one-line `ValueError` for any other value."""
    text = os.environ.get(name, "").strip()
    if not text:
        return None
    try:
        value = int(text)
    except ValueError:
        value = least - 1
    if value < least:
        raise ValueError(f"{name} must be an integer >= {least}, got {text!r}")
    return value
