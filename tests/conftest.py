import gc
import os

import pytest

# Compiled programs are cached on disk between test runs (and between processes).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/dockhomotopy-jax"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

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


def pytest_collection_modifyitems(config, items):
    if _runs_slow(config):
        return
    slow = [item for item in items if item.get_closest_marker("slow") is not None]
    if slow:
        config.hook.pytest_deselected(items=slow)
        items[:] = [item for item in items if item.get_closest_marker("slow") is None]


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
