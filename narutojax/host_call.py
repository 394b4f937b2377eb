"""Host calls inside compiled programs that JAX's persistent compilation cache can keep.

JAX does not write a program that uses ``io_callback`` / ``pure_callback`` to its persistent cache
(the callback is a process address baked into the program), so every process compiled the active
loop's chunk again (10-17 s on the 2-core CPU machine for the debug preset). ``host_call`` reaches
the host through one XLA FFI custom call instead (``host_call.cc``, built by setup.py beside the
hash-grid kernel): its operands are a *channel handle* (an int32 that the compiled function takes as
an ordinary argument, so it is not part of the program) and the call's arrays; its attribute
``kind`` (a CRC-32 of the call site's name and signature, the same in every process) picks the host
function registered on that channel while the program was traced. The C++ handler passes data
pointers to one ctypes dispatcher, which wraps them as NumPy arrays, runs the function under the
channel's lock and writes its results in place.

The call is side-effecting (never removed or merged), unordered like ``io_callback(ordered=False)``,
and under ``vmap`` runs once per batch element. Without the native library (no compiler at install)
or without a handle, or when the programs compile for another platform than the CPU (a GPU:
``narutojax.platform``), ``host_call`` falls back to ``io_callback``: the same values, only not cached.
A Python exception in the host function becomes an XLA runtime error that carries its text.
"""

from __future__ import annotations

import ctypes
import importlib.util
import threading
import traceback
import weakref
import zlib
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import io_callback

from narutojax import platform

EXTENSION = "narutojax._host_call"
TARGET = "narutojax_host_call"
_DISPATCH_TYPE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_int64, ctypes.c_int64, ctypes.POINTER(ctypes.c_void_p), ctypes.c_int64, ctypes.POINTER(ctypes.c_void_p))
_lock = threading.Lock()
_state: dict = {}  # "ok", "reason", "lib", "dispatch" once load() has run
_channels: weakref.WeakValueDictionary = weakref.WeakValueDictionary()  # handle -> HostChannel
_next_handle = [1]


class HostChannel:
    """The host functions one owner (an active loop) calls from its compiled programs.

    ``handle``: the process-unique int32 the compiled function receives as an argument; the
    functions are registered by ``host_call`` while a program is traced (kind -> (function,
    operand specs, result specs)). Calls on one channel run one at a time."""

    def __init__(self) -> None:
        with _lock:
            self.handle = _next_handle[0]
            _next_handle[0] += 1
            _channels[self.handle] = self
        self.functions: dict[int, tuple[Callable, tuple, tuple]] = {}
        self.lock = threading.Lock()

    def handle_array(self) -> jax.Array:
        """The handle as the () int32 argument of a compiled function."""
        return jnp.int32(self.handle)


def load() -> bool:
    """Load the native library, register its FFI target and set the dispatcher (once). -> whether it worked."""
    with _lock:
        if "ok" in _state:
            return _state["ok"]
        spec = importlib.util.find_spec(EXTENSION)
        if spec is None or not spec.origin:
            _state.update(ok=False, reason=f"the native host-call extension {EXTENSION} is not built")
            return False
        try:
            lib = ctypes.CDLL(spec.origin)
            lib.narutojax_host_call_set_error.argtypes = [ctypes.c_char_p]
            dispatch = _DISPATCH_TYPE(_dispatch)
            lib.narutojax_host_call_set_dispatch(dispatch)
            jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(lib.NarutojaxHostCall), platform="cpu")
            _state.update(ok=True, reason="", lib=lib, dispatch=dispatch)  # the callback object must outlive every call
        except (OSError, AttributeError, RuntimeError, ValueError) as err:
            _state.update(ok=False, reason=f"the native host-call extension {spec.origin} did not load: {err}")
        return _state["ok"]


def available() -> bool:
    """Whether host calls go through the cacheable FFI target (else through ``io_callback``)."""
    return load()


def kind_of(name: str, in_specs: Sequence, out_specs: Sequence) -> int:
    """The call site's id: CRC-32 of its name and signature (the same in every process). -> int."""
    signature = f"{name}|{[(tuple(s.shape), str(s.dtype)) for s in in_specs]}|{[(tuple(s.shape), str(s.dtype)) for s in out_specs]}"
    return zlib.crc32(signature.encode())


def host_call(channel: HostChannel | None, handle, name: str, fn: Callable, out_specs: Sequence[jax.ShapeDtypeStruct], *args):
    """Call ``fn(*numpy args) -> tuple of arrays`` on the host from traced code.

    channel / handle: the owner's ``HostChannel`` and its handle as traced by the compiled function
    (``channel.handle_array()`` passed in as an argument); either None: ``io_callback`` (not cached).
    name: the call site (with ``out_specs`` and the args' shapes it names the registered function);
    out_specs: the results' shapes and dtypes; args: arrays -> tuple of arrays like out_specs."""
    out_specs = tuple(out_specs)
    if channel is None or handle is None or not platform.native_ok() or not load():  # the FFI target is the CPU's only
        return tuple(io_callback(lambda *a: tuple(fn(*a)), out_specs, *args, ordered=False))
    args = tuple(jnp.asarray(a) for a in args)
    in_specs = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype) for a in args)
    kind = kind_of(name, in_specs, out_specs)
    channel.functions[kind] = (fn, in_specs, out_specs)  # a later trace of the same call site replaces it
    call = jax.ffi.ffi_call(TARGET, out_specs, has_side_effect=True, vmap_method="sequential")
    return tuple(call(jnp.asarray(handle, jnp.int32), *args, kind=np.int64(kind)))


def _view(address: int, spec) -> np.ndarray:
    """A NumPy view of ``spec``'s shape and dtype on the buffer at ``address``."""
    dtype = np.dtype(spec.dtype)
    count = int(np.prod(spec.shape, dtype=np.int64))
    if count == 0:
        return np.zeros(spec.shape, dtype)
    return np.frombuffer((ctypes.c_char * (count * dtype.itemsize)).from_address(address), dtype=dtype).reshape(spec.shape)


def _dispatch(kind, n_args, args, n_rets, rets) -> int:
    """The ctypes dispatcher the C++ handler calls: args[0] is the channel handle. -> 0, or 1 with the error set."""
    try:
        handle = int(_view(args[0], jax.ShapeDtypeStruct((), np.int32)))
        channel = _channels.get(handle)
        if channel is None:
            raise RuntimeError(f"host_call: no channel {handle} (its owner was garbage-collected)")
        registered = channel.functions.get(int(kind))
        if registered is None:
            raise RuntimeError(f"host_call: channel {handle} has no function of kind {int(kind)}")
        fn, in_specs, out_specs = registered
        if n_args != len(in_specs) + 1 or n_rets != len(out_specs):
            raise RuntimeError(f"host_call: kind {int(kind)} takes {len(in_specs)} operands and {len(out_specs)} results, got {n_args - 1} and {n_rets}")
        inputs = [_view(args[i + 1], spec).copy() for i, spec in enumerate(in_specs)]
        with channel.lock:
            outputs = tuple(fn(*inputs))
        if len(outputs) != len(out_specs):
            raise RuntimeError(f"host_call: kind {int(kind)} returned {len(outputs)} results, expected {len(out_specs)}")
        for i, (value, spec) in enumerate(zip(outputs, out_specs)):
            value = np.asarray(value)
            if value.shape != tuple(spec.shape):
                raise RuntimeError(f"host_call: result {i} of kind {int(kind)} has shape {value.shape}, expected {tuple(spec.shape)}")
            np.copyto(_view(rets[i], spec), value.astype(spec.dtype, copy=False))
        return 0
    except BaseException as err:  # noqa: BLE001 - every failure must reach XLA as an error, never unwind through C++
        message = f"{type(err).__name__}: {err}\n{traceback.format_exc(limit=8)}"
        _state["lib"].narutojax_host_call_set_error(message.encode("utf-8", "replace"))
        return 1


class BoundToChannel:
    """A jitted ``f(state, handle, *static)`` with a channel's handle bound: called as
    ``bound(state, *static)``; ``bound.lower(state, *static).compile()`` gives ``compiled(state)``."""

    def __init__(self, jitted: Callable, channel: HostChannel) -> None:
        self.jitted, self.channel = jitted, channel

    def __call__(self, state, *static):
        return self.jitted(state, self.channel.handle_array(), *static)

    def lower(self, state, *static) -> _BoundLowered:
        return _BoundLowered(self.jitted.lower(state, self.channel.handle_array(), *static), self.channel)


class _BoundLowered:
    """``Lowered`` of a ``BoundToChannel``: ``compile()`` -> callable (state) -> outputs."""

    def __init__(self, lowered, channel: HostChannel) -> None:
        self.lowered, self.channel = lowered, channel

    def compile(self) -> Callable:
        compiled, channel = self.lowered.compile(), self.channel
        return lambda state: compiled(state, channel.handle_array())
