"""Test-wide JAX settings: implicit rank promotion is an error; one persistent compilation cache
(~/.cache/narutojax/jax-tests, or $JAX_COMPILATION_CACHE_DIR; shared by the xdist workers, the
notebook kernels and the CLI subprocesses, which inherit the environment, and by later test runs and
fresh clones on the same machine) holding every program, the small eager ones too (threshold 0), so
that the mapper update, the planner and the eager helpers compile once per machine and JAX version,
not once per process. The cache key covers the program, the JAX/XLA versions and the flags, so an
entry is never stale. The loop's chunk (``run_chunk``) is cached too: it reaches the simulator through
``narutojax.host_call``'s FFI target, not through io_callback (whose programs JAX never persists)."""

import os
from pathlib import Path

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "narutojax" / "jax-tests"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import jax  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")
