"""Traced programs kept on disk (`_homotopy/_stored.py`): what goes into the key, what is
never stored, and a damaged entry."""

import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import dockhomotopy as dh
from dockhomotopy._homotopy import _stored
from dockhomotopy._homotopy._fresh import Pinned


def users_map(w, args):
    return w**3 - args


class UsersHomotopy(dh.AbstractHomotopy):
    def __call__(self, alpha, w, a, args):
        return alpha * (w**3 - args) + (1 - alpha) * (w - a)


def key(*args, **kwargs):
    return _stored._key(key, args, kwargs)


def test_the_key_follows_the_static_arguments_and_the_avals():
    pinned = Pinned(dh.FixedPointHomotopy(users_map), "print-1")
    a = jnp.zeros(3)
    base = key(dh.NormalFlow(), pinned, a)
    assert key(dh.NormalFlow(), pinned, a) == base  # deterministic
    assert key(dh.NormalFlow(), pinned, a + 1) == base  # array values are inputs
    assert key(dh.NormalFlow(), pinned, jnp.zeros(4)) != base
    assert key(dh.NormalFlow(), pinned, jnp.zeros(3, jnp.float32)) != base
    assert key(dh.NormalFlow(max_steps=7), pinned, a) != base
    assert key(dh.NormalFlow(), Pinned(dh.FixedPointHomotopy(users_map), "print-2"), a) != base
    assert key(dh.NormalFlow(), pinned, a, width=8) != key(dh.NormalFlow(), pinned, a, width=16)


def test_constants_in_closures_are_keyed_by_value():
    def closing_over(c):
        return lambda w, args: w - c

    keys = {key(Pinned(dh.FixedPointHomotopy(closing_over(c)), "f")) for c in (1.0, 2.0)}
    assert len(keys) == 2
    arrays = [np.arange(3.0), np.arange(3.0) + 1e-12]
    keys = {key(Pinned(dh.FixedPointHomotopy(closing_over(c)), "f")) for c in arrays}
    assert len(keys) == 2


@pytest.mark.parametrize(
    "unkeyable",
    [
        dh.FixedPointHomotopy(users_map),  # the user's code, without a fingerprint
        Pinned(UsersHomotopy(), "f"),  # the user's homotopy: its alpha < 1 is not traced
        object(),
    ],
)
def test_what_the_key_cannot_see_is_not_stored(unkeyable):
    with pytest.raises(_stored._Unkeyable):
        key(dh.NormalFlow(), unkeyable)


@pytest.fixture
def store(tmp_path):
    saved = _stored.directory()
    _stored.use_directory(tmp_path)
    yield tmp_path
    _stored.use_directory(saved)


@pytest.fixture(params=[None, "store"])
def directory(request, monkeypatch):
    # What a test runs with: no store (an earlier test's solve may have left one named), or
    # a fresh one.
    if request.param:
        return request.getfixturevalue("store")
    monkeypatch.setattr(_stored, "_directory", [None])
    return None


def double(x, *, scale):
    return {"y": scale * x, "n": 3}


def test_a_program_is_stored_loaded_and_a_damaged_entry_traced_again(store):
    x = jnp.arange(4.0)
    before = _stored.counts()

    def counted():  # whether an executable was kept too depends on JAX's cache: not here
        now = _stored.counts()
        return {k: now[k] - before[k] for k in ("loaded", "stored", "not_stored")}

    out = _stored.stored_jit(double)(x, scale=2.0)
    assert counted() == {"loaded": 0, "stored": 1, "not_stored": 0}
    assert out["n"] == 3 and np.array_equal(out["y"], 2 * np.arange(4.0))
    (entry,) = store.glob("*.exported")
    for executable in store.glob("*.executable"):
        executable.unlink()  # so that the trace is what the next call loads
    again = _stored.stored_jit(double)(x + 1, scale=2.0)  # a new process's first call
    assert counted() == {"loaded": 1, "stored": 1, "not_stored": 0}
    assert np.array_equal(again["y"], 2 * np.arange(1.0, 5.0))
    entry.write_bytes(b"not a program")
    healed = _stored.stored_jit(double)(x, scale=2.0)
    assert counted() == {"loaded": 1, "stored": 2, "not_stored": 0}
    assert np.array_equal(healed["y"], out["y"]) and entry.read_bytes() != b"not a program"
    _stored.stored_jit(double)(x, scale=3.0)  # another static value: another program
    assert counted()["stored"] == 3 and len(list(store.glob("*.exported"))) == 2


def shifted(x, *, by):
    return x + by


@pytest.mark.skipif(not _stored._one_cpu(), reason="executables are kept on one CPU device")
def test_a_program_compiled_here_is_kept_compiled_and_loaded_as_it_is(store, monkeypatch):
    # A constant no earlier run has compiled: XLA compiles the program here, not JAX's cache.
    by = float(np.random.default_rng().integers(1, 2**50))
    x = jnp.arange(4.0)
    before = _stored.counts()

    def counted():
        now = _stored.counts()
        return {k: now[k] - before[k] for k in now}

    out = _stored.stored_jit(shifted)(x, by=by)
    (executable,) = store.glob("*.executable")
    (entry,) = store.glob("*.exported")
    assert executable.name.startswith(entry.stem + "-")
    compiled = _stored.compiled()

    def no_lock(path):
        raise AssertionError("a program kept compiled took the machine's lock")

    with monkeypatch.context() as patched:  # loading it makes nothing: no lock is taken
        patched.setattr(_stored, "_one_process", no_lock)
        again = _stored.stored_jit(shifted)(x, by=by)  # a new process's first call
    assert counted() == {"loaded": 1, "stored": 1, "not_stored": 0, "executables": 1}
    assert _stored.compiled() == compiled + 1  # fetched, ready to run
    assert np.array_equal(again, out) and np.array_equal(out, np.arange(4.0) + by)
    # A damaged executable is removed, and the trace is loaded and compiled instead.
    executable.write_bytes(b"not a program")
    healed = _stored.stored_jit(shifted)(x + 1, by=by)
    assert counted() == {"loaded": 2, "stored": 1, "not_stored": 0, "executables": 1}
    assert np.array_equal(healed, out + 1)
    assert not executable.exists() or executable.read_bytes() != b"not a program"


def test_an_executable_is_named_for_its_machine_and_xla_flags(monkeypatch):
    path = Path("store") / "abc.exported"
    name = _stored._executable_path(path).name
    assert name.startswith("abc-") and name.endswith(".executable")
    flags = os.environ.get("XLA_FLAGS", "")
    monkeypatch.setenv("XLA_FLAGS", f"{flags} --xla_cpu_enable_fast_math=true")
    _stored._machine.cache_clear()
    try:
        assert _stored._executable_path(path).name != name
    finally:
        monkeypatch.undo()
        _stored._machine.cache_clear()
    assert _stored._executable_path(path).name == name


def test_a_trace_of_the_packages_own_map_is_reused_with_this_calls_arrays():
    from dockhomotopy._homotopy import _fresh

    problem, args = dh.example1(45.0)
    homotopy = dh.FixedPointHomotopy(problem.residual)
    first = _fresh.fresh(homotopy, problem.num_unknowns, args)
    other_args = dh.example1_args(30.0)
    second = _fresh.fresh(homotopy, problem.num_unknowns, other_args)
    assert second.closed is first.closed and second.fingerprint == first.fingerprint
    # The verification evaluates the trace with the arrays of the call at hand.
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(second.dynamic)]
    expected = [np.asarray(x) for x in jax.tree_util.tree_leaves((homotopy, other_args))]
    assert all(np.array_equal(x, y) for x, y in zip(leaves, expected, strict=True))
    # The user's code is traced afresh at every call (it may have changed).
    user = dh.FixedPointHomotopy(users_map)
    a, b = (_fresh.fresh(user, 3, jnp.zeros(3)) for _ in range(2))
    assert a.closed is not b.closed


def scaled(x, scale):
    return scale * x


def test_a_warm_call_neither_partitions_nor_keys_again(store, monkeypatch):
    calls = {"key": 0, "partition": 0}
    key_, partition_ = _stored._key, _stored.eqx.partition

    def counting_key(*a, **k):
        calls["key"] += 1
        return key_(*a, **k)

    def counting_partition(*a, **k):
        calls["partition"] += 1
        return partition_(*a, **k)

    monkeypatch.setattr(_stored, "_key", counting_key)
    monkeypatch.setattr(_stored.eqx, "partition", counting_partition)
    fun = _stored.stored_jit(double)
    outs = [fun(jnp.arange(4.0) + i, scale=2.0) for i in range(3)]
    assert calls == {"key": 1, "partition": 1}
    assert all(np.array_equal(o["y"], 2 * (np.arange(4.0) + i)) for i, o in enumerate(outs))
    assert all(o["n"] == 3 for o in outs)
    fun(jnp.arange(5.0), scale=2.0)  # another shape: another program
    fun(jnp.arange(5.0), scale=3.0)  # another static value: another program
    assert calls == {"key": 3, "partition": 3}


def test_static_leaves_are_told_apart_by_their_type(directory):
    fun = _stored.stored_jit(scaled)
    x = jnp.arange(3)  # integers: 1 * x stays integer, 1.0 * x does not
    assert fun(x, 1).dtype == x.dtype
    assert jnp.issubdtype(fun(x, 1.0).dtype, jnp.floating)
    assert fun(x, True).dtype == x.dtype  # True == 1, and hashes alike: a third program


def positive(x):
    return eqx.error_if(x, x < 0, "negative entries")


def test_a_program_that_calls_back_keeps_equinoxs_errors(directory, monkeypatch):
    monkeypatch.setenv("EQX_ON_ERROR", "raise")
    fun = _stored.stored_jit(positive)
    assert np.array_equal(fun(jnp.arange(3.0)), np.arange(3.0))
    for _ in range(2):  # the first call and a warm one
        with pytest.raises(eqx.EquinoxRuntimeError, match="negative entries"):
            fun(-jnp.arange(1.0, 4.0))


def test_keep_false_never_writes(store):
    fun = _stored.stored_jit(double, keep=False)
    assert np.array_equal(fun(jnp.arange(2.0), scale=2.0)["y"], [0.0, 2.0])
    assert list(store.iterdir()) == []


def test_code_key_is_kept_and_follows_what_it_spells():
    problem, args = dh.example1(45.0)
    homotopy = dh.FixedPointHomotopy(problem.residual)
    first = _stored.code_key("fresh", 9, homotopy, args)
    assert first is not None and _stored.code_key("fresh", 9, homotopy, args) == first
    assert _stored.code_key("fresh", 9, homotopy, dh.example1_args(30.0)) == first  # values
    assert _stored.code_key("fresh", 8, homotopy, args) != first
    assert _stored.code_key("fresh", -0.0) != _stored.code_key("fresh", 0.0)
    user = dh.FixedPointHomotopy(users_map)
    assert _stored.code_key("fresh", 3, user, jnp.zeros(3)) is None
    assert _stored.code_key("fresh", 3, user, jnp.zeros(3)) is None  # kept as None


def test_static_floats_are_told_apart_by_their_repr():
    fun = _stored.stored_jit(lambda x, c: jnp.copysign(jnp.ones_like(x), c))
    assert float(fun(jnp.zeros(2), 0.0)[0]) == 1.0
    assert float(fun(jnp.zeros(2), -0.0)[0]) == -1.0


def test_a_program_dropped_from_the_lookup_is_compiled_again(directory, monkeypatch):
    monkeypatch.setattr(_stored, "_KNOWN", 1)
    fun = _stored.stored_jit(double)
    before = _stored.compiled()
    for n in (4, 5, 4):  # the third call's program was dropped by the second's
        assert np.array_equal(fun(jnp.arange(float(n)), scale=2.0)["y"], 2 * np.arange(n))
    # Traced and compiled again; with a store, found again among its programs in memory.
    assert _stored.compiled() - before == (2 if directory else 3)
    fun(jnp.arange(4.0), scale=2.0)  # kept now
    assert _stored.compiled() - before == (2 if directory else 3)


def test_a_map_that_passed_its_checks_is_not_checked_again_in_a_later_process(store, monkeypatch):
    from dockhomotopy._homotopy import _track

    problem, args = dh.example1(45.0)
    homotopy = dh.FixedPointHomotopy(problem.residual)
    checked = []
    real = _track._check_map
    monkeypatch.setattr(_track, "_check_map", lambda *a: checked.append(a[1]) or real(*a))
    monkeypatch.setattr(_track, "_CHECKED", {})  # a new process: nothing checked yet
    _track.check_map(homotopy, jnp.zeros((2, 9)), args)
    assert checked == [9] and len(list(store.glob("*.noted"))) == 1
    monkeypatch.setattr(_track, "_CHECKED", {})
    _track.check_map(homotopy, jnp.zeros((2, 9)), args)
    assert checked == [9]  # the note of the first
    # The user's map is checked in every process (its code is not in the key), and a map
    # that fails its check is not noted.
    users = dh.FixedPointHomotopy(lambda w, args: w[:2])
    for _ in range(2):
        monkeypatch.setattr(_track, "_CHECKED", {})
        with pytest.raises(ValueError, match="shape"):
            _track.check_map(users, jnp.zeros((2, 3)), None)
    assert checked == [9, 3, 3] and len(list(store.glob("*.noted"))) == 1


def cubed(x):
    if x.shape[0] == 5:
        raise ValueError("no program for five")
    return x**3


def test_a_prefetched_program_is_ready_for_the_call_and_its_error_left_to_it(directory):
    fun = _stored.stored_jit(cubed)
    x = jnp.arange(3.0)
    before = _stored.compiled()
    fun.prefetch(x).join()
    assert _stored.compiled() == before + 1
    assert np.array_equal(fun(x), np.arange(3.0) ** 3)
    assert _stored.compiled() == before + 1  # the call found it ready
    assert fun.prefetch(x) is None  # ready: no thread
    fun.prefetch(jnp.zeros(5)).join()  # nothing raised here
    with pytest.raises(ValueError, match="five"):
        fun(jnp.zeros(5))


def test_one_process_at_a_time_makes_a_program_and_a_waiter_gives_up_in_time(tmp_path, monkeypatch):
    # `_one_process` is a lock of the machine (an fcntl lock on a file): a second holder,
    # even in this process, waits for the first; its file is gone once it is released; and
    # a waiter stops waiting after `_LOCK_WAIT` seconds.
    pytest.importorskip("fcntl")
    import threading
    import time

    path = tmp_path / "key.exported"
    lock = tmp_path / "key.lock"
    entered = []

    def second():
        with _stored._one_process(path):
            entered.append(time.monotonic())

    with _stored._one_process(path):
        assert lock.exists()
        waiter = threading.Thread(target=second)
        waiter.start()
        time.sleep(0.5)
        assert entered == [] and waiter.is_alive()  # waiting
        released = time.monotonic()
    waiter.join(timeout=10)
    assert len(entered) == 1 and entered[0] >= released
    assert not lock.exists()
    monkeypatch.setattr(_stored, "_LOCK_WAIT", 0.3)
    with _stored._one_process(path):
        start = time.monotonic()
        second()  # gives up after 0.3 s, and runs without the lock
        assert 0.25 < entered[1] - start < 5
    assert not lock.exists()


# Two processes on one store, let go at the same moment. Tracing `slow_shift` takes a second
# (a sleep, at trace time only), so they need its program at once; each prints its counts.
RACE = """
import sys, time
from pathlib import Path
import jax
jax.config.update("jax_enable_x64", True)
import jax.numpy as jnp
from dockhomotopy._homotopy import _stored
from tests.homotopy.test_stored import slow_shift
_stored.use_directory(Path(sys.argv[1]))
program = _stored.stored_jit(slow_shift)
x = jnp.arange(3.0)
print("ready", flush=True)
sys.stdin.readline()
assert program(x, by=2.0).tolist() == [2.0, 3.0, 4.0]
print(_stored.counts()["stored"], _stored.counts()["executables"], flush=True)
"""


def slow_shift(x, *, by):
    import time

    time.sleep(1.0)
    return x + by


@pytest.mark.skipif(not _stored._one_cpu(), reason="executables are kept on one CPU device")
def test_two_processes_that_need_one_program_at_once_compile_it_once(tmp_path):
    # Without the machine's lock both would trace and compile it (both `stored`); with it,
    # one makes it and the other, having waited, loads it compiled.
    pytest.importorskip("fcntl")
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    # A JAX cache of their own: a program that an earlier run left in the suite's cache
    # would come from there, and such a program is not kept compiled.
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax"))
    children = [
        subprocess.Popen(
            [sys.executable, "-c", RACE, str(tmp_path / "programs")],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            cwd=root,
            env=env,
        )
        for _ in range(2)
    ]
    for child in children:
        assert child.stdout.readline().strip() == "ready"
    for child in children:
        child.stdin.write("go\n")
        child.stdin.flush()
    outs = sorted(child.communicate(timeout=300)[0].split() for child in children)
    assert [child.returncode for child in children] == [0, 0]
    assert outs == [["0", "1"], ["1", "0"]]  # one loaded the executable, one stored it
    assert len(list((tmp_path / "programs").glob("*.executable"))) == 1
    assert list((tmp_path / "programs").glob("*.lock")) == []
