"""Traced programs kept on disk: a warm process loads them instead of tracing them again.

JAX's persistent compilation cache (`dockhomotopy._cache`) skips XLA's compile in a second
process, but not the tracing to a jaxpr and the lowering to StableHLO that come before it:
for Example 1 about 1.8 s of a warm 4 s command (`benchmarks/README.md`, "Session 13").
`stored_jit(fun)` is `eqx.filter_jit(fun)` that also keeps each program it traces as a
serialized `jax.export.Exported`, in the directory `use_directory` names (the compile
cache's `programs/` folder; none: programs traced in this process only). A later process
with the same key deserializes it (milliseconds), and JAX's compile cache then supplies the
executable. Within a process, a program is compiled once and then called with its
arguments' arrays alone (`stored_jit`).

In a process of one CPU device, a program that XLA compiled here is also kept compiled
(`jax.experimental.serialize_executable`), beside its trace, under a name that adds a digest
of the machine (the CPU's model and instruction sets, XLA's version, `XLA_FLAGS`). A later
process on the same machine loads that executable and calls it: no lowering, and no compile
cache lookup, which hashes the lowered program (Example 1's command: 1.72 s -> 1.40 s,
`benchmarks/README.md`, "Session 24"). Only an executable compiled here is kept: one that
JAX's compile cache supplied loads, when serialized again, without some of its functions.
Programs on several devices keep to the trace and JAX's cache (an executable is bound to
its device).

Processes that need one program at once (`track_batch`'s worker processes, each with its
share of the same batch; two commands started together) make it once: one process of the
machine at a time holds a lock on the program's key while it traces, exports and compiles
it, and another waits for it and then loads what it kept (`_one_process`). This saves the
machine's cores, not the waiting: the waiter would have taken as long to compile it. A
program that is kept compiled already is loaded without the lock.

The key is a digest of everything the trace depends on:

- the program (the function's module and qualified name), the text of every module of this
  package, and the versions of Python, JAX, jaxlib, equinox, lineax, optimistix and diffrax,
  the machine's architecture and JAX backend, the x64 flag and `EQX_ON_ERROR`;
- the arguments: for each array its shape, dtype and weak type (values are inputs of the
  program); for everything else (`eqx.filter_jit`'s static part) its value, spelled out by
  `_tokens`: numbers and strings by `repr`, containers and `eqx.Module`s field by field,
  functions and classes by module and qualified name, with the contents of their closures
  and defaults (arrays there are constants of the program: by their bytes).

A function or class from outside this package and the JAX libraries is code the key cannot
see, so a program whose arguments hold one is not stored (traced in this process only), with
one exception: the user's map inside a `Pinned` homotopy, which carries the fingerprint of the
map's current trace (`_fresh.py`). A map whose Python changed traces differently, gets
another fingerprint, and so another key. What a fingerprint cannot see (a custom derivative
rule that changed while its function did not) can at worst steer a path: each answer is
still checked against a fresh trace of the map, outside these programs.

Anything unusual is not stored and the run goes on: an argument the key cannot spell, a
program `jax.export` refuses (one that calls back into Python: it runs through
`eqx.filter_jit`), an entry that cannot be read or written. `counts()` says how often each
happened in this process.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import os
import pickle
import platform
import sys
import tempfile
import threading
import time
import types
from collections import OrderedDict
from pathlib import Path

import equinox as eqx
import jax
import numpy as np
from jax.experimental import serialize_executable

# The libraries whose code a key covers by their versions (and this package by its text).
_COVERED = ("dockhomotopy", "jax", "jaxlib", "equinox", "lineax", "optimistix", "diffrax")
_BUILTIN = ("builtins", "math", "operator", "numpy", "jaxtyping", "typing", "functools")
_FORMAT = 1  # of an entry on disk; a change starts the store afresh
_MEMO = 64  # stored programs of one function kept in memory
# Programs of one function that calls find by their lookup, the newest 1024: one dropped
# is traced and compiled again when met again.
_KNOWN = 1024
# The longest a process waits for another that makes the same program (`_one_process`).
_LOCK_WAIT = 600.0

_lock = threading.Lock()
_directory: list[Path | None] = [None]
_counts = {"loaded": 0, "stored": 0, "not_stored": 0, "executables": 0}
_compiled = [0]


_EMPTY = object()


class _Unkeyable(Exception):
    pass


def use_directory(directory: Path | None) -> None:
    """Keep programs in `directory` (created when first written); None: keep none."""
    _directory[0] = None if directory is None else Path(directory)


def directory() -> Path | None:
    """Where programs are kept now (None: nowhere)."""
    return _directory[0]


def compiled() -> int:
    """How many programs `stored_jit` functions have compiled (or fetched from JAX's
    compile cache) in this process: a call that leaves it unchanged ran warm."""
    return _compiled[0]


def counts() -> dict[str, int]:
    """This process's programs so far: `loaded` from disk, `stored` (traced, then written),
    and `not_stored` (calls, each counted, of programs the store could not keep: see the
    module docstring); of those loaded, `executables` came as compiled code, neither
    lowered nor compiled here. A program is counted when it is loaded or stored, not at
    each call."""
    return dict(_counts)


@functools.cache
def _environment() -> str:
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.blake2b(str(_FORMAT).encode(), digest_size=20)
    # The pickled structure of the outputs, and the machine the programs were traced for.
    digest.update(f"{sys.version_info[:2]}{platform.machine()}".encode())
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode())
        digest.update(path.read_bytes())
    for name in _COVERED[1:]:
        try:
            digest.update(f"{name}={importlib.metadata.version(name)}".encode())
        except importlib.metadata.PackageNotFoundError:
            digest.update(f"{name}=?".encode())
    return digest.hexdigest()


def _one_cpu() -> bool:
    # Where a compiled executable may be kept and loaded: a process of one CPU device, on
    # which every array of a call lies (a loaded executable is bound to its device).
    return jax.default_backend() == "cpu" and jax.device_count() == 1 and _lapack_ready()


@functools.cache
def _lapack_ready() -> bool:
    # JAX points its LAPACK kernels at scipy's when it first lowers a call of one (as it
    # does for a deserialized export); an executable loaded without lowering would call
    # them unset. False (no executables kept or loaded) where JAX's way of doing that
    # has changed.
    try:
        from jax._src.lax import linalg

        linalg.initialize_lapack()
        return True
    except Exception:
        return False


@functools.cache
def _machine() -> str:
    # What a compiled executable depends on beyond its program: the CPU it was compiled
    # for (its model and instruction sets), XLA's version and its flags.
    device = jax.devices()[0]
    digest = hashlib.blake2b(platform.machine().encode(), digest_size=8)
    digest.update(f"{device.client.platform_version}|{device.device_kind}".encode())
    digest.update(os.environ.get("XLA_FLAGS", "").encode())
    try:
        with open("/proc/cpuinfo") as f:
            lines = {line.split(":")[0].strip(): line for line in f if ":" in line}
        digest.update(f"{lines.get('model name')}{lines.get('flags')}".encode())
    except OSError:
        digest.update(platform.processor().encode())
    return digest.hexdigest()


def _trusted(obj) -> bool:
    root = (getattr(obj, "__module__", None) or "").split(".")[0]
    return root in _COVERED or root in _BUILTIN


def _bytes(x) -> str:
    x = np.asarray(x)
    return hashlib.blake2b(np.ascontiguousarray(x).tobytes(), digest_size=16).hexdigest()


def _tokens(x, out: list, *, top: bool, pinned: bool) -> None:
    # `top`: an argument's own leaves (arrays are inputs: their avals), not a closure's
    # (arrays are constants: their values). `pinned`: inside a fingerprinted homotopy.
    from ._fresh import Pinned
    from ._maps import AbstractHomotopy

    add = out.append
    if isinstance(x, (jax.Array, np.ndarray, np.generic)) and not isinstance(x, jax.core.Tracer):
        aval = jax.typeof(x)
        add(("array", aval.shape, aval.dtype.str, bool(getattr(aval, "weak_type", False))))
        if not top:
            add(_bytes(x))
    elif isinstance(x, jax.core.Tracer):
        raise _Unkeyable("a traced value")
    elif x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        add((type(x).__name__, repr(x)))
    elif isinstance(x, enum.Enum):
        add(("enum", type(x).__module__, type(x).__qualname__, x.name))
    elif isinstance(x, (np.dtype, jax.ShapeDtypeStruct)):
        add(("dtype", repr(x)))
    elif isinstance(x, (tuple, list)):
        add((type(x).__name__, len(x)))
        for item in x:
            _tokens(item, out, top=top, pinned=pinned)
    elif isinstance(x, dict):
        add(("dict", len(x)))
        for k in sorted(x, key=repr):
            _tokens(k, out, top=False, pinned=pinned)
            _tokens(x[k], out, top=top, pinned=pinned)
    elif isinstance(x, eqx.Module):
        cls = type(x)
        # A homotopy of the user's own is code the fingerprint does not see (its map at
        # alpha < 1); the user's problem or map inside a package homotopy is.
        if not (_trusted(cls) or (pinned and not isinstance(x, AbstractHomotopy))):
            raise _Unkeyable(f"{cls.__module__}.{cls.__qualname__}")
        add(("module", cls.__module__, cls.__qualname__))
        inner = pinned or (isinstance(x, Pinned) and bool(x.fingerprint))
        for field in dataclasses.fields(x):
            add(field.name)
            _tokens(getattr(x, field.name, None), out, top=top, pinned=inner)
    elif isinstance(x, functools.partial):
        add("partial")
        _tokens((x.func, x.args, x.keywords), out, top=False, pinned=pinned)
    elif isinstance(x, types.MethodType):
        add("method")
        _tokens((x.__func__, x.__self__), out, top=top, pinned=pinned)
    elif isinstance(x, type):
        if not (_trusted(x) or pinned):
            raise _Unkeyable(f"{x.__module__}.{x.__qualname__}")
        add(("class", x.__module__, x.__qualname__))
    elif isinstance(x, types.FunctionType):
        if not (_trusted(x) or pinned):
            raise _Unkeyable(f"{x.__module__}.{x.__qualname__}")
        add(("function", x.__module__, x.__qualname__))
        cells = [c.cell_contents for c in (x.__closure__ or ()) if _filled(c)]
        _tokens((cells, x.__defaults__, x.__kwdefaults__), out, top=False, pinned=pinned)
    elif isinstance(x, types.BuiltinFunctionType) or (callable(x) and _trusted(type(x))):
        if isinstance(x, types.BuiltinFunctionType):
            add(("builtin", getattr(x, "__module__", ""), getattr(x, "__qualname__", repr(x))))
        else:  # a JAX or equinox callable object (a jitted or wrapped function, a ufunc)
            wrapped = getattr(x, "__wrapped__", None)
            if wrapped is None:
                raise _Unkeyable(type(x).__qualname__)
            add(("wrapper", type(x).__module__, type(x).__qualname__))
            _tokens(wrapped, out, top=False, pinned=pinned)
    else:
        raise _Unkeyable(type(x).__qualname__)


def _filled(cell) -> bool:
    try:
        return cell.cell_contents is not _EMPTY
    except ValueError:  # a cell not yet assigned
        return False


def _key(fun, args, kwargs) -> str:
    out: list = [_environment(), fun.__module__, fun.__qualname__]
    out.append(("x64", bool(jax.config.jax_enable_x64), os.environ.get("EQX_ON_ERROR", "")))
    out.append(("backend", jax.default_backend()))
    _tokens((args, kwargs), out, top=True, pinned=False)
    return hashlib.blake2b(repr(out).encode(), digest_size=20).hexdigest()


def _lookup(tree) -> tuple[list, tuple]:
    # `tree`'s array leaves, and a hashable stand-in for the rest: its structure, the
    # arrays' shapes and dtypes, the other leaves with their types (floats by `repr`: -0.0
    # and 0.0 are equal), and `_settings()`. It is what `eqx.filter_jit` keys its traces
    # by, and it decides `_key`'s value as long as no closure's contents change in place
    # (functions are compared as objects).
    leaves, structure = jax.tree_util.tree_flatten(tree)
    arrays = [x for x in leaves if eqx.is_array(x)]
    others = tuple(
        None if eqx.is_array(x) else (type(x), repr(x) if isinstance(x, float) else x)
        for x in leaves
    )
    avals = tuple((x.shape, x.dtype, getattr(x, "weak_type", False)) for x in arrays)
    return arrays, (structure, others, avals, _settings())


_CODE_KEYS: OrderedDict = OrderedDict()  # `code_key`'s answers by `_lookup`, the newest 256


def code_key(*parts) -> str | None:
    """The key of `parts` as `stored_jit` keys its arguments (arrays by their avals), or
    None where they hold code the key cannot see: user code outside a fingerprinted
    homotopy, or a traced value. An answer is kept by `_lookup(parts)`, so that parts met
    again are not spelled out again."""
    arrays, lookup = _lookup(parts)
    if any(isinstance(x, jax.core.Tracer) for x in arrays):
        return None
    try:
        return _CODE_KEYS[lookup]
    except KeyError:
        pass
    except TypeError:  # a leaf that cannot be hashed
        lookup = None
    try:
        key = _key(code_key, parts, {})
    except _Unkeyable:
        key = None
    if lookup is not None:
        with _lock:
            _CODE_KEYS[lookup] = key
            if len(_CODE_KEYS) > 256:
                _CODE_KEYS.popitem(last=False)
    return key


def noted(key: str) -> bool:
    """Whether `note(key)` was called for the program store named now (an earlier process's
    note counts): a fact about the code that `code_key` gave `key`, such as a map that
    passed its checks. False without a store."""
    where = _directory[0]
    return where is not None and (where / f"{key}.noted").is_file()


def note(key: str) -> None:
    """Keep `key` (see `noted`) in the program store named now; nothing without one."""
    where = _directory[0]
    if where is not None:
        _write(where / f"{key}.noted", lambda: b"")


def _example(tree):
    # The output's structure, picklable: arrays as their avals, the static rest as it is.
    return jax.tree_util.tree_map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype) if eqx.is_array(x) else x, tree
    )


class _Program:
    # One compiled program, called with the flat arrays of its arguments: `call` is a
    # `jax.jit` of a function of those arrays (a deserialized export's, or `_flat`'s) or a
    # loaded executable of one, and `example` the output's structure (`_example`).
    def __init__(self, call, example):
        self.call, self.example = call, example
        self.leaves, self.treedef = jax.tree_util.tree_flatten(example)

    def __call__(self, leaves):
        outputs = iter(self.call(*leaves))
        return jax.tree_util.tree_unflatten(
            self.treedef,
            [next(outputs) if isinstance(x, jax.ShapeDtypeStruct) else x for x in self.leaves],
        )


def _flat(fun, treedef, static, box):
    # `fun` as a function of its arguments' arrays alone (`static`: the rest, from
    # `eqx.partition`), returning its output's arrays; `box["example"]` gets the output's
    # structure when it is traced.
    def flat(*leaves):
        a, k = eqx.combine(jax.tree_util.tree_unflatten(treedef, leaves), static)
        out = fun(*a, **k)
        box["example"] = _example(out)
        return [x for x in jax.tree_util.tree_leaves(out) if eqx.is_array(x)]

    return flat


def _calls_back(jaxpr) -> bool:
    # Whether a traced program (its jaxpr, nested ones included) calls back into Python.
    todo, seen = [jaxpr], set()
    while todo:
        inner = todo.pop()
        inner = getattr(inner, "jaxpr", inner)  # a ClosedJaxpr's Jaxpr
        if id(inner) in seen:
            continue
        seen.add(id(inner))
        for eqn in inner.eqns:
            if "callback" in eqn.primitive.name:
                return True
            for value in eqn.params.values():
                for item in value if isinstance(value, (tuple, list)) else (value,):
                    if hasattr(getattr(item, "jaxpr", item), "eqns"):
                        todo.append(item)
    return False


def _load(path: Path) -> _Program | None:
    # None for a missing entry, and for a damaged or foreign one (traced again, overwritten).
    try:
        with open(path, "rb") as f:
            blob, example = pickle.load(f)
        return _Program(jax.jit(jax.export.deserialize(blob).call), example)
    except Exception:
        return None


def _executable_path(path: Path) -> Path:
    return path.with_name(f"{path.stem}-{_machine()}.executable")


def _load_executable(path: Path) -> _Program | None:
    # The compiled program kept beside the traced one at `path`, or None: missing (another
    # machine's has another name), or damaged (then removed; the traced one is loaded).
    where = _executable_path(path)
    try:
        with open(where, "rb") as f:
            payload, trees, example = pickle.load(f)
        return _Program(serialize_executable.deserialize_and_load(payload, *trees), example)
    except FileNotFoundError:
        return None
    except Exception:
        with contextlib.suppress(OSError):
            where.unlink()
        return None


def _export(fun, leaves, treedef, static):
    box = {}
    avals = [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    exported = jax.export.export(jax.jit(_flat(fun, treedef, static, box)))(*avals)
    return exported, box["example"]


def _save(path: Path, exported, example) -> None:
    _write(path, lambda: pickle.dumps((exported.serialize(), example)))


def _save_executable(path: Path, compiled, example) -> None:
    def blob():
        payload, *trees = serialize_executable.serialize(compiled)
        return pickle.dumps((payload, trees, example))

    _write(_executable_path(path), blob)


@contextlib.contextmanager
def _one_process(path: Path):
    # Holds `path`'s `.lock` file, which one process of the machine holds at a time, for as
    # long as it makes the program at `path` (trace, export, compile): another process that
    # needs the same program waits for it, then loads what it kept, instead of compiling it
    # a second time alongside. The lock goes with its holder, even one that is killed.
    # Waits at most `_LOCK_WAIT` seconds (then makes the program itself); without `fcntl`
    # (Windows) or a store that cannot hold the file, it takes no lock.
    where = path.with_suffix(".lock")
    held = None
    try:
        import fcntl

        end = time.monotonic() + _LOCK_WAIT
        where.parent.mkdir(parents=True, exist_ok=True)
        while held is None and time.monotonic() <= end:
            fd = os.open(where, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                # The file its holder removed on release is not the lock: open the new one.
                if _inode(where) == os.fstat(fd).st_ino:
                    held = fd
            except BlockingIOError:
                time.sleep(0.02)
            finally:
                if held is None:
                    os.close(fd)
    except (ImportError, OSError):
        pass
    try:
        yield
    finally:
        if held is not None:
            with contextlib.suppress(OSError):
                os.unlink(where)  # before the release: a waiter then sees another inode
            os.close(held)


def _inode(path: Path) -> int | None:
    try:
        return os.stat(path).st_ino
    except FileNotFoundError:
        return None


def _write(path: Path, blob) -> None:
    try:
        data = blob()
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, delete=False, prefix=".new-") as f:
            f.write(data)
        os.replace(f.name, path)  # whole or not at all, for a process reading it now
    except Exception:
        pass  # not kept: the next process traces or compiles it again


_local = threading.local()  # `hit`: whether this thread's compile came from JAX's cache


def _listen(event: str, **kwargs) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _local.hit = True


@functools.cache
def _listening() -> None:
    jax.monitoring.register_event_listener(_listen)


def _compile(lowered):
    # The compiled program, and whether XLA compiled it here: an executable that JAX's
    # compile cache supplied cannot be serialized again whole (its functions are missing
    # when such a copy is loaded), so only one compiled here is kept.
    _listening()
    _local.hit = False
    compiled = lowered.compile()
    return compiled, not _local.hit


def _count_compile() -> None:
    with _lock:
        _compiled[0] += 1


def _settings() -> tuple:
    # What a program depends on besides its arguments, as a call's lookup sees it.
    return _directory[0], bool(jax.config.jax_enable_x64), os.environ.get("EQX_ON_ERROR", "")


def stored_jit(fun, *, keep: bool = True):
    """`eqx.filter_jit(fun)`, whose traced programs (and, on one CPU device, those XLA
    compiled here) are kept on disk while `use_directory` names a directory (see the
    module docstring), and never with `keep=False`. Under a trace (inside `jit`, `grad` or
    `vmap`) it is `eqx.filter_jit(fun)` alone.

    Each program is compiled once per process and then called with its arguments' arrays
    alone, through `jax.jit`'s dispatch. A call looks it up by `_lookup` of its arguments
    (their tree structure, the arrays' shapes and dtypes, the other leaves with their
    types, the store's directory, the x64 flag and `EQX_ON_ERROR`): a warm call neither
    partitions its arguments as equinox does nor computes the store's key. A program that
    calls back into Python (`eqx.error_if` where `EQX_ON_ERROR` is not "nan", a debug
    print) is called through `eqx.filter_jit`, which turns an error raised there into a
    readable one.

    Host threads that call one program for the first time at once (`track_batch`'s
    `threads`) trace and compile it once: the first compiles it (`lower().compile()`,
    which fills JAX's in-memory caches) while the others wait, and then all run it.

    `stored_jit(fun).prefetch(*args, **kwargs)` makes the program of those arguments ready
    on a background thread, for a call that follows (the end game's, while the pools run):
    loading an executable releases the GIL. It returns the thread, or None where the
    program is ready already."""
    jitted = eqx.filter_jit(fun)
    memo: OrderedDict[str, _Program] = OrderedDict()  # the newest `_MEMO` stored programs
    ready: set = set()  # the stored programs compiled in this process, by key
    # By a call's lookup key, the newest `_KNOWN`: (the `_Program` to call, or None for
    # `eqx.filter_jit`; whether a call counts as `not_stored`).
    known: OrderedDict = OrderedDict()
    locks: dict = {}

    def lock_for(key) -> threading.Lock:
        with _lock:
            return locks.setdefault(key, threading.Lock())

    def plain(args, kwargs, leaves, treedef, static) -> _Program | None:
        # The program traced and compiled here, not stored; None (`eqx.filter_jit`,
        # compiled here) for one that calls back into Python.
        box = {}
        flat = jax.jit(_flat(fun, treedef, static, box))
        traced = flat.trace(*leaves)
        if _calls_back(traced.jaxpr):
            jitted.lower(*args, **kwargs).compile()
            _count_compile()
            return None
        traced.lower().compile()
        _count_compile()
        return _Program(flat, box["example"])

    def remember(key, program) -> None:
        memo[key] = program
        if len(memo) > _MEMO:
            memo.popitem(last=False)

    def kept_compiled(path, key) -> _Program | None:
        # The program at `path` as this machine keeps it compiled, loaded and ready to call;
        # None where there is none (another machine's, or not made yet).
        program = _load_executable(path) if _one_cpu() else None
        if program is not None:
            with _lock:
                _counts["loaded"] += 1
                _counts["executables"] += 1
            remember(key, program)
            ready.add(key)
            _count_compile()
        return program

    def stored(path, leaves, treedef, static) -> _Program | None:
        # The traced program at `path`, from disk or traced and written there; None if
        # jax.export refuses it.
        program = _load(path)
        if program is not None:
            counted = "loaded"
        else:
            try:
                exported, example = _export(fun, leaves, treedef, static)
            except Exception:  # refused by jax.export (a host callback): plain jit
                return None
            _save(path, exported, example)
            program = _Program(jax.jit(exported.call), example)
            counted = "stored"
        with _lock:
            _counts[counted] += 1
        return program

    def keyed(where, args, kwargs, leaves, treedef, static) -> _Program | None:
        # The stored program of these arguments (compiled in this process once), or None
        # where the key cannot spell them or jax.export refuses the program.
        try:
            key = _key(fun, args, kwargs)
        except _Unkeyable:
            return None
        path = where / f"{key}.exported"
        with lock_for(key):  # one thread traces, writes and compiles; the others wait
            program = memo.get(key)
            if program is not None and key in ready:
                return program
            if program is None:  # a program kept compiled is loaded without the lock
                program = kept_compiled(path, key)
                if program is not None:
                    return program
            with _one_process(path):  # a program to make: one process of the machine
                return make(path, key, leaves, treedef, static)

    def make(path, key, leaves, treedef, static) -> _Program | None:
        # `keyed`'s program, made ready in this process: kept compiled by the process this
        # one waited for, else loaded or traced, then compiled.
        program = memo.get(key)
        if program is None:
            program = kept_compiled(path, key)
            if program is not None:
                return program
            program = stored(path, leaves, treedef, static)
            if program is None:
                return None
            remember(key, program)
        if key not in ready:
            compiled, fresh = _compile(program.call.lower(*leaves))
            if fresh and _one_cpu():  # for the next process: neither lowered nor compiled
                _save_executable(path, compiled, program.example)
            ready.add(key)
            _count_compile()
        return program

    def first(lookup, args, kwargs):
        # A call whose program this process has not looked up yet.
        dynamic, static = eqx.partition((args, kwargs), eqx.is_array)
        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        with lock_for(lookup):
            entry = known.get(lookup)
            if entry is None:
                where, program = lookup[-1][0], None
                if where is not None:
                    program = keyed(where, args, kwargs, leaves, treedef, static)
                not_stored = where is not None and program is None
                if program is None:
                    program = plain(args, kwargs, leaves, treedef, static)
                entry = (program, not_stored)
                with _lock:
                    known[lookup] = entry
                    if len(known) > _KNOWN:
                        known.popitem(last=False)
        return entry

    def find(args, kwargs) -> tuple[list, tuple | None, tuple | None]:
        # A call's arrays, its lookup key and its `known` entry (None: not met yet). The key
        # is None for equinox's own path: under a trace (the call is part of the caller's
        # program), or with a leaf that cannot be hashed.
        arrays, lookup = _lookup((args, kwargs))
        if any(isinstance(x, jax.core.Tracer) for x in arrays):
            return arrays, None, None
        if not keep:  # as if no directory were named
            lookup = (*lookup[:3], (None, *lookup[3][1:]))
        try:
            return arrays, lookup, known.get(lookup)
        except TypeError:
            return arrays, None, None

    @functools.wraps(fun)
    def call(*args, **kwargs):
        arrays, lookup, entry = find(args, kwargs)
        if lookup is None:
            return jitted(*args, **kwargs)
        if entry is None:
            entry = first(lookup, args, kwargs)
        program, not_stored = entry
        if not_stored:
            with _lock:
                _counts["not_stored"] += 1
        return jitted(*args, **kwargs) if program is None else program(arrays)

    def prefetch(*args, **kwargs) -> threading.Thread | None:
        # The program of these arguments made ready (loaded, or traced and compiled) on a
        # background thread (returned, started), for a call that comes later; an error is
        # left to that call. None where it is ready already, or is equinox's to make.
        _, lookup, entry = find(args, kwargs)
        if lookup is None or entry is not None:
            return None

        def ready_it():
            try:
                first(lookup, args, kwargs)
            except Exception:
                pass

        thread = threading.Thread(target=ready_it, daemon=True)
        thread.start()
        return thread

    call.jitted = jitted
    call.prefetch = prefetch
    return call
