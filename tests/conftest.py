import os

# Compiled programs are cached on disk between test runs (and between processes).
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", os.path.expanduser("~/.cache/dockhomotopy-jax"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    # An XLA CPU executable holds hundreds of memory mappings (about 360 for a small map's
    # tracker), and JAX keeps every executable it compiled. The whole suite in one process
    # passed the kernel's limit of 65530 mappings (vm.max_map_count) and segfaulted inside
    # XLA; freeing them after each test module keeps it under 25000.
    yield
    jax.clear_caches()
    gc.collect()
