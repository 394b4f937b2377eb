"""Native CPU kernel of the multi-resolution hash encoding, called through JAX's FFI.

``encode(spec, table, points)`` has the values of ``encoding.hash_encode_batch``'s XLA path (the
reference, kept for GPU/TPU and as ``mapping.encoding_backend = "xla"``): the same corner rows bit
for bit, features equal up to float rounding. ``hashgrid_cpu.cc`` does one pass per point over
its levels x 8 corners in registers (corner row, trilinear weight, row read); the table gradient
is a scatter-add split by level (each level's rows are summed by one thread in point order), so
results are bit-identical for any thread count and run to run.

Build and loading. ``setup.py`` compiles ``hashgrid_cpu.cc`` as an optional setuptools extension
``narutojax.mapping._hashgrid_cpu`` against the XLA FFI headers that jaxlib ships
(``jaxlib/include``; jaxlib is in ``build-system.requires``, so PEP 517 build isolation has them).
It is a plain shared library with four C symbols and no Python bindings: ctypes loads it,
``jax.ffi.pycapsule`` wraps each handler and ``jax.ffi.register_ffi_target`` registers it for
platform "cpu". Nothing but the C ABI of the typed XLA FFI crosses, so no nanobind/pybind is
needed. Without a compiler the install still succeeds (one warning line) and ``available()`` is
False: ``encoding_backend = "auto"`` then uses XLA, ``"native"`` raises ``build_hint()``.

Differentiation: a custom VJP whose table gradient is the native scatter-add and whose points'
gradient is a second native pass (per point and level, the trilinear weights' derivatives times
each corner row's dot with the cotangent; points split over threads). The mapper's ray points do not
depend on parameters, and XLA removes the unused points' call there; bundle adjustment
(``mapping.bundle_adjust``) and the tracker differentiate through the points. Forward mode (jvp) is
not available through a custom VJP (the Gauss-Newton tracker uses the ``xla_autodiff`` path).
``vmap`` works (sequentially, one call per batch element).
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
import threading

import jax
import jax.numpy as jnp
import numpy as np

EXTENSION = "narutojax.mapping._hashgrid_cpu"
TARGETS = {"encode": "narutojax_hash_encode", "table_grad": "narutojax_hash_table_grad", "point_grad": "narutojax_hash_point_grad", "rows": "narutojax_hash_rows"}
_SYMBOLS = {"encode": "NarutojaxHashEncode", "table_grad": "NarutojaxHashTableGrad", "point_grad": "NarutojaxHashPointGrad", "rows": "NarutojaxHashRows"}
_lock = threading.Lock()
_state: dict = {}  # "ok": bool, "reason": str once load() has run


def library_path() -> str | None:
    """Path of the compiled extension inside the installed package, or None when it was not built."""
    spec = importlib.util.find_spec(EXTENSION)
    return None if spec is None or not spec.origin else spec.origin


def build_hint() -> str:
    """How to build the extension (for error messages)."""
    return (
        "build it by reinstalling the package with a C++17 compiler on PATH: `make install` or "
        "`pip install -e '.[dev]'` (editable), or `pip install .`; the build needs jaxlib's XLA FFI headers, "
        "which pip installs into the build environment (jaxlib is in build-system.requires)"
    )


def load() -> bool:
    """Load the extension and register its FFI targets for platform "cpu" (once). -> whether it worked."""
    with _lock:
        if "ok" in _state:
            return _state["ok"]
        path = library_path()
        if path is None:
            _state.update(ok=False, reason=f"the native hash-grid extension {EXTENSION} is not built")
        elif not hasattr(jax, "ffi") or not hasattr(jax.ffi, "register_ffi_target"):
            _state.update(ok=False, reason=f"jax {jax.__version__} has no jax.ffi (needs jax >= 0.4.36)")
        else:
            try:
                lib = ctypes.CDLL(path)
                for key, symbol in _SYMBOLS.items():
                    jax.ffi.register_ffi_target(TARGETS[key], jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
                _state.update(ok=True, reason="", path=path)
            except (OSError, AttributeError, RuntimeError, ValueError) as err:
                _state.update(ok=False, reason=f"the native hash-grid extension {path} did not load: {err}")
        return _state["ok"]


def available() -> bool:
    """Whether the native kernel is built and registered."""
    return load()


def unavailable_reason() -> str:
    """Why ``available()`` is False ('' when it is True)."""
    load()
    return _state["reason"]


def require() -> None:
    """Raise a RuntimeError naming the config field and how to build the kernel, unless it is available."""
    if not load():
        raise RuntimeError(f"MappingConfig.encoding_backend='native': {_state['reason']}; {build_hint()}")


def _layout_attrs(spec) -> dict:
    """The level layout of a HashGridSpec as FFI attributes (float32 / int64 / int32 arrays)."""
    return {
        "scales": np.asarray(spec.scales, np.float32),
        "resolutions": np.asarray(spec.resolutions, np.int64),
        "level_sizes": np.asarray(spec.level_sizes, np.int64),
        "dense": np.asarray(spec.dense, np.int32),
        "bound_min": np.asarray(spec.bound_min, np.float32),
        "bound_inv_extent": np.float32(1.0) / np.asarray(spec.bound_extent, np.float32),  # encoding.inverse_extent
    }


def _forward(spec, table, points, n_threads: int) -> jax.Array:
    out = jax.ShapeDtypeStruct((points.shape[0], spec.out_dim), jnp.float32)
    call = jax.ffi.ffi_call(TARGETS["encode"], out, vmap_method="sequential")
    return call(table, points, **_layout_attrs(spec), n_threads=np.int32(n_threads))


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 3))
def _encode(spec, table, points, n_threads):
    return _forward(spec, table, points, n_threads)


def _encode_fwd(spec, table, points, n_threads):
    return _forward(spec, table, points, n_threads), (table, points)


def _encode_bwd(spec, n_threads, saved, cotangent):
    table, points = saved
    cotangent = cotangent.astype(jnp.float32)
    attrs = {**_layout_attrs(spec), "n_threads": np.int32(n_threads)}
    grad = jax.ffi.ffi_call(TARGETS["table_grad"], jax.ShapeDtypeStruct(table.shape, jnp.float32), vmap_method="sequential")(table, points, cotangent, **attrs)
    # The points' gradient: a separate call without side effects, so XLA drops it where nothing uses it
    # (the mapper's ray points do not depend on parameters; bundle adjustment's do).
    point_grad = jax.ffi.ffi_call(TARGETS["point_grad"], jax.ShapeDtypeStruct(points.shape, jnp.float32), vmap_method="sequential")(table, points, cotangent, **attrs)
    return grad, point_grad


_encode.defvjp(_encode_fwd, _encode_bwd)


def encode(spec, table, points, n_threads: int = 0) -> jax.Array:
    """Hash features of many world points with the native kernel (needs ``available()``).

    spec: HashGridSpec, table: (L, T, F) float32, points: (N, 3) -> (N, L * F) float32, level-major
    per point as ``encoding.hash_encode_batch``. Reverse-mode differentiable in ``table`` and in the
    points (forward mode is not: a custom VJP). n_threads: 0 uses every core; the result does not
    depend on it.
    """
    require()
    return _encode(spec, jnp.asarray(table, jnp.float32), jnp.asarray(points, jnp.float32), int(n_threads))


def table_grad(spec, table, points, cotangent, n_threads: int = 0) -> jax.Array:
    """The table gradient alone: sum over points and corners of w_c cotangent at row_c.

    table: (L, T, F) (only its shape is used), points: (N, 3), cotangent: (N, L * F) -> (L, T, F).
    """
    require()
    grad, _ = _encode_bwd(spec, int(n_threads), (jnp.asarray(table, jnp.float32), jnp.asarray(points, jnp.float32)), cotangent)
    return grad


def corner_rows(spec, table, points) -> tuple[jax.Array, jax.Array]:
    """The kernel's corner rows into the flat (L T, F) table and trilinear weights (for tests).

    table: (L, T, F) (shape only), points: (N, 3) -> rows (N, L, 8) int32, weights (N, L, 8) float32.
    """
    require()
    n = points.shape[0]
    shapes = (jax.ShapeDtypeStruct((n, spec.n_levels, 8), jnp.int32), jax.ShapeDtypeStruct((n, spec.n_levels, 8), jnp.float32))
    call = jax.ffi.ffi_call(TARGETS["rows"], shapes, vmap_method="sequential")
    return tuple(call(jnp.asarray(table, jnp.float32), jnp.asarray(points, jnp.float32), **_layout_attrs(spec)))
