"""Wall-time medians: the one timing helper of ``narutojax bench``, the planning bench and the
module rows of a run's ``timing.json`` (a leaf module: it imports nothing of the package)."""

from __future__ import annotations

import time

import numpy as np


def median_ms(fn, repeats: int = 5) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeats`` calls (after one warm-up).

    ``fn`` must wait for its own result (``jax.block_until_ready``) when it dispatches JAX work."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times))
