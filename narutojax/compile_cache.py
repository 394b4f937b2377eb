"""JAX's persistent compilation cache for narutojax's host programs.

The mapper, the first frame and the planner compile for seconds to tens of seconds on a CPU. With
the cache on, a second run of the same configuration (a rerun, another trial in a new process, a
sweep worker, a notebook kernel) loads them from disk instead, the loop's chunk program too: it
calls the simulator through ``narutojax.host_call`` (an FFI target), since JAX never persists a
program with io_callback host callbacks (the fallback without the native library, when each process
compiles the chunk once; ``timing.json`` ``loop_compile_s``). The cache key covers
the program, the JAX/XLA versions and the flags, so a stale entry is never used.

The CLI (except ``narutojax bench``, which measures compile times), the sweep workers and the
test suite turn it on; library users call ``enable()`` themselves if they want it.
"""

from __future__ import annotations

import os
from pathlib import Path

ENV = "NARUTOJAX_JAX_CACHE"  # a folder, or "off"
MIN_COMPILE_SECONDS = 0.5  # compilations faster than this are not worth a disk entry


def default_dir() -> Path | None:
    """The cache folder: $NARUTOJAX_JAX_CACHE, else ~/.cache/narutojax/jax; None when the variable is "off"."""
    value = os.environ.get(ENV, "").strip()
    if value.lower() in ("off", "0", "false", "no"):
        return None
    return Path(value).expanduser() if value else Path.home() / ".cache" / "narutojax" / "jax"


def _configured_dir() -> str | None:
    import jax

    return jax.config.jax_compilation_cache_dir


def enable(path=None) -> Path | None:
    """Turn the persistent compilation cache on at ``path`` (default ``default_dir()``).

    An already configured cache folder (e.g. from JAX_COMPILATION_CACHE_DIR) is kept.
    -> the folder in use, or None when the cache is off.
    """
    import jax

    current = _configured_dir()
    if current:
        return Path(current)
    folder = Path(path).expanduser() if path is not None else default_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"{ENV}: cannot create the compilation cache folder {folder}: {err}") from None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return folder
