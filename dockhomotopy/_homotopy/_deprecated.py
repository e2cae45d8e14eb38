"""Deprecation warnings for the tracker's renamed API, each given once per process."""

from __future__ import annotations

import warnings

# The keys of the warnings already given (tests clear it to see a warning again).
WARNED: set[str] = set()


def warn_once(key: str, message: str, stacklevel: int = 3) -> None:
    """A `DeprecationWarning` with `message`, the first time `key` is seen."""
    if key in WARNED:
        return
    WARNED.add(key)
    warnings.warn(message, DeprecationWarning, stacklevel=stacklevel)
