"""Test-wide JAX settings: implicit rank promotion is an error; one persistent compilation cache
(under .pytest_cache, shared by the xdist workers and the notebook kernels, which inherit the
environment) so that the same debug loop is compiled once per test run, not once per process."""

import os
from pathlib import Path

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "jax"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
