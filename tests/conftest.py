import gc
import os

import pytest

# Compiled programs are cached on disk between test runs (and between processes).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/dockhomotopy-jax"))
# Every program, however quick to compile: a test module, a subprocess (the CLI, a benchmark,
# a notebook kernel: they inherit the environment) and the other xdist worker then load what
# an earlier one compiled, instead of compiling it again. The package's own default, too.
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
# The suite compiles with LLVM's optimisations off (XLA's default level is 3): most of its
# time goes into compiling programs that then run for milliseconds, and level 0 compiles
# them in about 60-75% of the time (`benchmarks/README.md`, "Session 12"). The numbers differ
# only in rounding: same result codes, roots to 1e-12, and
# `tests/test_xla.py::test_the_suites_optimisation_level_changes_only_rounding` checks that
# against the default level in a subprocess. An XLA_FLAGS that names a level keeps it
# (`XLA_FLAGS=--xla_backend_optimization_level=3` runs the suite as users compile).
OPT_LEVEL_FLAG = "--xla_backend_optimization_level"
if OPT_LEVEL_FLAG not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {OPT_LEVEL_FLAG}=0".strip()

# No worker processes unless a test asks for them (tests/homotopy/test_workers.py): the
# automatic choice would start them once the process has tracked for 2 s, and each worker
# would then compile the programs of the tests that follow, a second time.
os.environ.setdefault("DOCKHOMOTOPY_WORKERS", "0")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs",
    float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
)

# The slowest tests (whole CLI commands, notebooks, benchmarks, large batches) are marked
# `slow`. In development `python -m pytest` leaves them out; `--all` runs every test (the
# README's and CI's command), `-m EXPR` selects by marker as usual, and a test named by its
# node id (`file.py::test`) always runs.


pytest_plugins = ["pytester"]  # tests/test_packaging.py runs this file's selection


def pytest_addoption(parser):
    parser.addoption(
        "--all",
        action="store_true",
        default=False,
        help="also run the tests marked slow (the README's and CI's test command)",
    )


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "slow: among the slowest tests; left out unless --all, -m or its node id"
    )


def _runs_slow(config) -> bool:
    named = any("::" in str(arg) for arg in config.args)
    return config.getoption("--all") or bool(config.option.markexpr) or named


def _module_fixtures(item) -> list[str]:
    # The module-scoped fixtures an item uses, defined in its own test module.
    info = getattr(item, "_fixtureinfo", None)
    module = item.nodeid.split("::")[0]
    return [
        name
        for name, defs in (info.name2fixturedefs.items() if info else ())
        if any(d.scope == "module" and d.baseid == module for d in defs)
    ]


def pytest_collection_modifyitems(config, items):
    if not _runs_slow(config):
        slow = [item for item in items if item.get_closest_marker("slow") is not None]
        if slow:
            config.hook.pytest_deselected(items=slow)
            items[:] = [item for item in items if item.get_closest_marker("slow") is None]
    # Under pytest-xdist (`-n auto --dist loadgroup`, the README's command): the tests that
    # share an expensive module-scoped fixture (a whole `reproduce` run, a compiled solver)
    # go to one worker, so that the fixture runs once; and the slow tests are handed out
    # first, so that no long test starts last and keeps one worker busy alone at the end.
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue  # a group of its own choosing (it must hold its module fixtures' users)
        for name in _module_fixtures(item):
            item.add_marker(pytest.mark.xdist_group(f"{item.nodeid.split('::')[0]}::{name}"))
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def pytest_report_header(config):
    if not _runs_slow(config):
        return "slow tests left out: `python -m pytest --all` runs every test"
    return None


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    # An XLA CPU executable holds hundreds of memory mappings (about 360 for a small map's
    # tracker), and JAX keeps every executable it compiled. The whole suite in one process
    # passed the kernel's limit of 65530 mappings (vm.max_map_count) and segfaulted inside
    # XLA; freeing them after each test module keeps it under 25000.
    yield
    jax.clear_caches()
    gc.collect()
