"""The persistent compilation cache of `solve`, `sweep` and the command line: a second process
loads every program the first compiled, the switches turn it off, and the user's own JAX
cache settings are left alone."""

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import pytest

from dockhomotopy import _cache, cli

ROOT = Path(__file__).resolve().parents[1]

# A fresh process that counts JAX's cache events during one `dh.solve` of a small problem
# (the tracker's programs, at a cost the suite can afford) whose step budget ends most paths
# `max_steps_reached`: failures must come back from cached programs as they came from fresh
# ones. `argv[1]` is "solve" or "off" (DOCKHOMOTOPY_CACHE=0 and an anchor count `solve`
# rejects: nothing is tracked, but the cache is decided).
CHILD = textwrap.dedent(
    """
    import json, sys
    import jax
    import jax.numpy as jnp
    from jax import monitoring
    import dockhomotopy as dh
    from dockhomotopy._homotopy import _stored

    class Polar(dh.AbstractProblem):
        @property
        def num_unknowns(self):
            return 2

        def residual(self, w, args):
            return jnp.stack([w[0] * jnp.cos(w[1]), w[0] * jnp.sin(w[1])]) - args

    problem, args, solver = Polar(), jnp.array([1.0, 1.0]), dh.NormalFlow(max_steps=3)
    counts = {"hits": 0, "requests": 0}
    events = {
        "/jax/compilation_cache/cache_hits": "hits",
        "/jax/compilation_cache/compile_requests_use_cache": "requests",
    }

    def listen(event, **kwargs):
        if event in events:
            counts[events[event]] += 1

    monitoring.register_event_listener(listen)
    results = None
    if sys.argv[1] == "solve":
        report = dh.solve(problem, args, num_anchors=8, classify=False, width=8, solver=solver)
        results = report.results
    else:
        try:
            dh.solve(problem, args, num_anchors=0)
        except ValueError:
            pass
        jax.jit(lambda x: jnp.sin(x) * 2)(args).block_until_ready()
    print(json.dumps({
        "directory": str(dh.use_compile_cache()),
        "jax_directory": jax.config.jax_compilation_cache_dir,
        "min_compile_time": jax.config.jax_persistent_cache_min_compile_time_secs,
        "results": results,
        "programs": _stored.counts(),
        "programs_directory": str(_stored.directory()),
        **counts,
    }))
    """
)


def _env(**more) -> dict:
    # The suite's own JAX cache (tests/conftest.py) is a user's setting: not in the child.
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_", "DOCKHOMOTOPY_"))}
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    env.update(more)
    return env


def _child(mode: str, **env) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, mode],
        env=_env(**env),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_second_process_loads_every_program_from_the_cache(tmp_path):
    cache = tmp_path / "cache"
    first = _child("solve", DOCKHOMOTOPY_CACHE_DIR=str(cache))

    def entries(folder):
        return sorted(p.name for p in folder.iterdir() if p.is_file() and p.name[0] != ".")

    written, traced = entries(cache), entries(cache / "programs")
    assert first["directory"] == str(cache)
    assert first["min_compile_time"] == 0.0
    assert first["requests"] > 5
    # Every program compiled was stored: none calls back into Python, none was too quick.
    assert len(written) == first["requests"] - first["hits"]
    # The tracker's three programs (start, a tier of the pool, finish) and the anchors'
    # draw were kept as traced, the map a user's problem inside the package's homotopy (its
    # fingerprint is in the key). The verification of the answers is not: its argument is
    # the user's problem class itself, code the key cannot see (`_homotopy/_stored.py`).
    # XLA compiled them in this process, so they were kept compiled too: one executable
    # beside each trace (`.exported`).
    assert first["programs_directory"] == str(cache / "programs")
    assert first["programs"] == {"loaded": 0, "stored": 4, "not_stored": 1, "executables": 0}
    stems = sorted(p.split(".")[0] for p in traced if p.endswith(".exported"))
    assert len(stems) == 4
    assert sorted(p.split("-")[0] for p in traced if p.endswith(".executable")) == stems
    second = _child("solve", DOCKHOMOTOPY_CACHE_DIR=str(cache))
    assert second["programs"] == {"loaded": 4, "stored": 0, "not_stored": 1, "executables": 4}
    # The four executables were loaded as they are: JAX's cache was not asked for them.
    assert second["requests"] == first["requests"] - 4
    assert second["hits"] == second["requests"]  # nothing compiled again
    assert entries(cache) == written and entries(cache / "programs") == traced
    assert second["results"] == first["results"]
    assert first["results"]["max_steps_reached"] >= 1
    assert first["results"]["successful"] >= 1
    # Without the executables, the traces are loaded and JAX's cache compiles them; what it
    # supplies is not kept as an executable (it would load incomplete).
    for name in traced:
        if name.endswith(".executable"):
            (cache / "programs" / name).unlink()
    third = _child("solve", DOCKHOMOTOPY_CACHE_DIR=str(cache))
    assert third["programs"] == {"loaded": 4, "stored": 0, "not_stored": 1, "executables": 0}
    assert third["hits"] == third["requests"] == first["requests"]
    assert entries(cache / "programs") == [f"{stem}.exported" for stem in stems]
    assert third["results"] == first["results"]


def test_turned_off_nothing_is_stored(tmp_path):
    cache = tmp_path / "cache"
    out = _child("off", DOCKHOMOTOPY_CACHE="0", DOCKHOMOTOPY_CACHE_DIR=str(cache))
    assert out["directory"] == "None" and out["jax_directory"] is None
    assert out["requests"] >= 1 and out["hits"] == 0
    assert out["min_compile_time"] == 1.0  # JAX's own default, untouched
    assert out["programs_directory"] == "None"
    assert not cache.exists()


@pytest.fixture
def no_user_cache(monkeypatch):
    # `plan` as in a process whose user configured no JAX cache (this suite's conftest does).
    saved = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    yield
    jax.config.update("jax_compilation_cache_dir", saved)


def test_where_the_cache_goes(tmp_path, no_user_cache):
    xdg = {"XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert _cache.plan(xdg) == (tmp_path / "xdg" / "dockhomotopy" / "jax", None)
    assert (tmp_path / "xdg" / "dockhomotopy" / "jax").is_dir()
    home = Path("~/.cache/dockhomotopy/jax").expanduser()
    assert _cache.default_cache_dir({"XDG_CACHE_HOME": "relative/dir"}) == home  # XDG rule
    moved = {**xdg, "DOCKHOMOTOPY_CACHE_DIR": str(tmp_path / "mine")}
    assert _cache.plan(moved) == (tmp_path / "mine", None)
    for off in ("0", "off", "False", " no "):
        assert _cache.plan({**moved, "DOCKHOMOTOPY_CACHE": off}) == (None, None)
    assert _cache.plan({**moved, "DOCKHOMOTOPY_CACHE": "1"}) == (tmp_path / "mine", None)
    assert _cache.plan(moved, enabled=False) == (None, None)


def test_bad_settings_mean_no_cache_and_one_line(tmp_path, no_user_cache):
    blocker = tmp_path / "file"
    blocker.write_text("")
    directory, message = _cache.plan({"DOCKHOMOTOPY_CACHE_DIR": str(blocker / "sub")})
    assert directory is None
    assert "DOCKHOMOTOPY_CACHE_DIR" in message and "\n" not in message
    # The default place unusable: no cache, silently.
    assert _cache.plan({"XDG_CACHE_HOME": str(blocker)}) == (None, None)
    directory, message = _cache.plan({"DOCKHOMOTOPY_CACHE": "maybe"})
    assert directory is None and "DOCKHOMOTOPY_CACHE='maybe'" in message and "\n" not in message


def test_the_users_jax_cache_is_left_alone(tmp_path):
    # This suite configures JAX's cache itself (tests/conftest.py), as a user may.
    assert jax.config.jax_compilation_cache_dir
    env = {"DOCKHOMOTOPY_CACHE_DIR": str(tmp_path / "mine")}
    assert _cache.plan(env) == (None, None)
    assert not (tmp_path / "mine").exists()
    assert _cache.use_compile_cache() == Path(jax.config.jax_compilation_cache_dir)
    assert jax.config.jax_persistent_cache_min_compile_time_secs == 0.0  # conftest's


@pytest.mark.parametrize("flag, enabled", [([], True), (["--no-cache"], False)])
def test_the_command_line_switch(flag, enabled, monkeypatch):
    seen = []
    monkeypatch.setattr(cli.dh, "use_compile_cache", lambda **kw: seen.append(kw["enabled"]))
    monkeypatch.setattr(cli, "_run_solve", lambda ns: 0)
    assert cli.main(["solve", "--example", "1", *flag]) == 0
    assert seen == [enabled]
