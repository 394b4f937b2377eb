"""The platform the programs traced now compile for, the one place every native path asks.

Native code reaches XLA through FFI targets registered for the CPU only (the hash-encoding kernel,
``mapping.native_encoding``; the simulator's host call, ``host_call``). Off the CPU the encoding
runs its XLA path and host calls go through ``io_callback``, so a program traced on a GPU machine
never carries a CPU-only custom call. JAX traces for its default backend unless told otherwise.
"""

from __future__ import annotations

import jax


def compile_platform() -> str:
    """'cpu', 'gpu' (CUDA or ROCm) or another backend name: JAX's default backend, for which the
    programs traced now are compiled."""
    backend = jax.default_backend()
    return "gpu" if backend in ("gpu", "cuda", "rocm") else backend


def native_ok() -> bool:
    """Whether the CPU-only FFI targets may be used in the programs traced now."""
    return compile_platform() == "cpu"
