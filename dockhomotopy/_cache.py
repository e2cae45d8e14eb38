"""JAX's persistent compilation cache, on by default for `solve`, `sweep` and the command line.

Compiling the tracker takes tens of seconds; running it, a fraction of one. JAX can keep
compiled programs on disk and load them in the next process instead of compiling again, but
only once told where (`jax_compilation_cache_dir`), and by default it stores only programs that
took a second or more to compile. `use_compile_cache` tells it, once per process, at the first
`solve`, `sweep` or command (never at import):

- where: `$DOCKHOMOTOPY_CACHE_DIR` if set, else `dockhomotopy/jax` in the user's cache
  directory (`$XDG_CACHE_HOME/dockhomotopy/jax`, or `~/.cache/dockhomotopy/jax`; the
  platform's own place through `platformdirs` where that is installed);
- what: every program (`jax_persistent_cache_min_compile_time_secs` to 0, unless set; JAX's
  `jax_persistent_cache_min_entry_size_bytes` already stores entries of any size). The
  small programs matter: a run compiles dozens of them, each a few tenths of a second.

Nothing is changed where the user has a say already: a JAX cache configured by the user
(`JAX_COMPILATION_CACHE_DIR`, `jax.config.update("jax_compilation_cache_dir", ...)`) is used
as it is, thresholds included, and `jax_enable_compilation_cache=False` keeps it off.
`DOCKHOMOTOPY_CACHE=0` (or `off`, `false`, `no`) or the command's `--no-cache` leave JAX's
cache as JAX has it (off, unless configured by the user).

Bad settings never stop a run: a cache directory that cannot be created or written means no
cache, silently for the default place (a read-only home directory is not the user's error),
with a one-line `RuntimeWarning` for a `DOCKHOMOTOPY_CACHE_DIR` the user set; so does a
`DOCKHOMOTOPY_CACHE` value that is neither on nor off.

Equinox's runtime errors: JAX never stores a program that calls back into Python
(`eqx.error_if` lowers to a `jax.pure_callback` wherever its condition is not known at trace
time), and `EQX_ON_ERROR=nan` removes those callbacks by turning every such error into NaNs.
This package needs neither: every program of `solve`, `sweep` and the command line returns
its failures as `RESULTS` codes (`throw=False` for diffrax, lineax and optimistix alike), so
none holds a callback, all are stored, and what a failed path reports is what it reported
before. Only `track(..., throw=True)` raises, from a small check made after the compiled
tracker has run; that check is not stored (it compiles in milliseconds) and the tracker is.
`EQX_ON_ERROR` is left as the user set it.

Traced programs: the compile cache skips XLA's compile, not the tracing and lowering before
it (about half of a warm command's time). So the same directory's `programs/` folder keeps
the tracker's programs as traced (`_homotopy/_stored.py`, `jax.export`), on and off with the
compile cache: a warm process loads them instead of tracing again, and on a machine of one
CPU device it keeps them compiled too, so that the next process neither lowers them nor
looks them up in JAX's cache.

JAX's cache key includes the cache directory's path (through an XLA option JAX sets from
it), so moving the cache starts it afresh. The cache is not pruned: delete the directory to
reclaim its space (a few MB per problem and anchor count).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path

import jax

from ._homotopy import _stored

CACHE_ENV = "DOCKHOMOTOPY_CACHE"
"""The switch: `DOCKHOMOTOPY_CACHE=0` (or off, false, no) turns the cache off."""
CACHE_DIR_ENV = "DOCKHOMOTOPY_CACHE_DIR"
"""Where the cache goes, instead of the user's cache directory."""

PROGRAMS = "programs"
"""The folder of the compile cache's directory that holds traced programs."""
_OFF = ("0", "off", "false", "no")
_ON = ("", "1", "on", "true", "yes")
# JAX's default threshold; a different value was set by the user.
_JAX_MIN_COMPILE_TIME = 1.0
_MIN_COMPILE_TIME_ENV = "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"

_lock = threading.Lock()
_decided: list[Path | None] = []  # empty until the first call of the process


def default_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """`dockhomotopy/jax` in the user's cache directory: `$XDG_CACHE_HOME` when it is an
    absolute path (the XDG rule), else `~/.cache`; on macOS and Windows the platform's own
    cache directory when `platformdirs` is installed."""
    environ = os.environ if environ is None else environ
    xdg = environ.get("XDG_CACHE_HOME", "")
    if xdg and os.path.isabs(xdg):
        return Path(xdg) / "dockhomotopy" / "jax"
    if sys.platform in ("darwin", "win32"):
        try:
            import platformdirs
        except ImportError:
            pass
        else:
            return Path(platformdirs.user_cache_dir("dockhomotopy", appauthor=False)) / "jax"
    return Path("~/.cache").expanduser() / "dockhomotopy" / "jax"


def _switch(environ: Mapping[str, str]) -> str:
    # `DOCKHOMOTOPY_CACHE` as compared with `_OFF` and `_ON`.
    return environ.get(CACHE_ENV, "").strip().lower()


def _writable(directory: Path) -> str | None:
    # None if files can be made in `directory` (created if missing), else the reason.
    try:
        directory.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".probe-"):
            pass
    except OSError as e:
        return e.strerror or type(e).__name__
    return None


def plan(environ: Mapping[str, str], *, enabled: bool = True) -> tuple[Path | None, str | None]:
    """What `use_compile_cache` does, decided from the environment and JAX's configuration
    without changing either (it may create the cache directory, to see that it can).

    **Arguments:**

    - `environ`: the environment variables (`os.environ`).
    - `enabled`: False for the command's `--no-cache`.

    **Returns:** `(directory, warning)`: the directory to configure (None: configure
    nothing), and the one-line warning to give (None: none).
    """
    if not jax.config.jax_enable_compilation_cache:
        return None, None  # the user turned JAX's cache off
    if jax.config.jax_compilation_cache_dir:
        return None, None  # the user's own cache: used as configured
    switch = _switch(environ)
    if switch not in _OFF + _ON:
        return None, (
            f"{CACHE_ENV}={environ[CACHE_ENV]!r} is neither on (1, on, true, yes) nor off "
            "(0, off, false, no); compiled programs are not cached"
        )
    if switch in _OFF or not enabled:
        return None, None
    chosen = environ.get(CACHE_DIR_ENV, "").strip()
    directory = Path(chosen).expanduser().absolute() if chosen else default_cache_dir(environ)
    reason = _writable(directory)
    if reason is None:
        return directory, None
    if chosen:
        return None, (
            f"{CACHE_DIR_ENV}={chosen}: cannot write there ({reason}); compiled programs "
            "are not cached"
        )
    return None, None  # the default place is unusable: no cache, silently


def _warn(message: str) -> None:
    warnings.warn(message, RuntimeWarning, stacklevel=4)


def setup(*, enabled: bool = True, warn: Callable[[str], None] | None = None) -> Path | None:
    """`use_compile_cache` for the command line: with `enabled=False` (`--no-cache`) it
    configures nothing, and `warn(message)` gives its one-line warnings."""
    with _lock:
        if not _decided:
            directory, message = plan(os.environ, enabled=enabled)
            if message is not None:
                (warn or _warn)(message)
            if directory is not None:
                jax.config.update("jax_compilation_cache_dir", str(directory))
                user_threshold = _MIN_COMPILE_TIME_ENV in os.environ or (
                    jax.config.jax_persistent_cache_min_compile_time_secs != _JAX_MIN_COMPILE_TIME
                )
                if not user_threshold:
                    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
            _decided.append(directory)
        decided = _decided[0]
    user_dir = jax.config.jax_compilation_cache_dir
    if decided is None and user_dir and jax.config.jax_enable_compilation_cache:
        decided = Path(user_dir)
    # The traced programs go with the compiled ones, in a folder JAX's cache ignores (it
    # reads only the `*-cache` files of its own directory): `_homotopy/_stored.py`.
    keep = decided is not None and enabled and _switch(os.environ) not in _OFF
    _stored.use_directory(decided / PROGRAMS if keep else None)
    return decided


def use_compile_cache(
    *, enabled: bool = True, warn: Callable[[str], None] | None = None
) -> Path | None:
    """Keeps the programs JAX compiles in this process on disk, and loads those an earlier
    process compiled instead of compiling them again (JAX's persistent compilation cache).

    `dh.solve`, `dh.sweep` and the `dockhomotopy` command call it at their first call; call
    it yourself before your first `dh.track_batch` or `dh.track` to get the same. The first
    call of a process decides; later calls change nothing.

    - Where: `$DOCKHOMOTOPY_CACHE_DIR`, else `$XDG_CACHE_HOME/dockhomotopy/jax` (default
        `~/.cache/dockhomotopy/jax`). Every program is stored, however quickly it compiled.
    - Off: `DOCKHOMOTOPY_CACHE=0` (the command also takes `--no-cache`).
    - A JAX cache you configured yourself (`JAX_COMPILATION_CACHE_DIR` or
        `jax.config.update("jax_compilation_cache_dir", ...)`) is used as you set it, and
        `jax_enable_compilation_cache=False` keeps every cache off.
    - A directory that cannot be written means no cache: silently for the default place,
        with a one-line `RuntimeWarning` for one you set in `DOCKHOMOTOPY_CACHE_DIR`.

    Nothing else changes: results, result codes and errors are those of an uncached run
    (see the `dockhomotopy._cache` module docstring for equinox's runtime errors).

    **Arguments:**

    - `enabled`: False configures nothing (the command's `--no-cache`), as
        `DOCKHOMOTOPY_CACHE=0` does.
    - `warn`: called with each one-line warning instead of `warnings.warn`.

    **Returns:** the directory compiled programs go to (yours, when you configured JAX's
    cache), or None when no cache is on.
    """
    return setup(enabled=enabled, warn=warn)
