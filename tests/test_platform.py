"""The native paths choose by the platform the programs compile for (narutojax.platform; issue 39).

Without a GPU here, the platform is reported as "gpu": then no program carries a CPU-only FFI target
(the host call goes through io_callback, the encoding through XLA), and the programs without host
calls (the map update, the goal search, E-RRT) lower for CUDA with ``jax.export``, which a CPU-only
jaxlib can do."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import export

from narutojax import config as C
from narutojax import host_call, platform
from narutojax.mapping import encoding, native_encoding
from narutojax.mapping.frame import Frame
from narutojax.mapping.mapper import make_mapper
from narutojax.planning import rrt
from narutojax.planning.goal_search import goal_search, goal_space
from narutojax.planning.volumes import volumes_from_arrays

NATIVE_TARGETS = (host_call.TARGET, "narutojax_hash")  # the CPU-only FFI targets' name prefixes


@pytest.fixture
def on_gpu(monkeypatch):
    """The programs traced in the test compile for a GPU (as on a machine whose default backend is one)."""
    monkeypatch.setattr(platform, "compile_platform", lambda: "gpu")


def _uses_native_target(text: str) -> bool:
    return any(name in text for name in NATIVE_TARGETS)


def _host_program(channel):
    def fn(x):
        return (np.asarray(x) * 2).astype(np.float32), np.asarray(x.sum() > 0)

    spec = (jax.ShapeDtypeStruct((3,), jnp.float32), jax.ShapeDtypeStruct((), jnp.bool_))
    return lambda x, handle: host_call.host_call(channel, handle, "twice", fn, spec, x)


def test_the_platform_is_the_default_backend_named_plainly():
    assert platform.compile_platform() == jax.default_backend() == "cpu" and platform.native_ok()


@pytest.mark.skipif(not host_call.available(), reason="the native host-call extension is not built")
def test_a_host_call_uses_the_ffi_target_on_the_cpu_only(monkeypatch):
    channel = host_call.HostChannel()
    x = jnp.arange(3, dtype=jnp.float32)
    on_cpu = jax.jit(_host_program(channel)).lower(x, channel.handle_array()).as_text()
    assert host_call.TARGET in on_cpu
    monkeypatch.setattr(platform, "compile_platform", lambda: "gpu")
    off_cpu = jax.jit(_host_program(channel)).lower(x, channel.handle_array()).as_text()
    assert host_call.TARGET not in off_cpu and "callback" in off_cpu
    y, positive = jax.jit(_host_program(channel))(x, channel.handle_array())  # the callback path, same values
    np.testing.assert_array_equal(np.asarray(y), [0.0, 2.0, 4.0]) and bool(positive)


def test_the_encoding_takes_xla_off_the_cpu(on_gpu):
    assert encoding.encoding_kernel("auto") == "xla" and encoding.encoding_kernel("xla") == "xla"
    if native_encoding.available():
        with pytest.raises(RuntimeError, match="encoding_backend='native' runs on the CPU only, the programs compile for 'gpu'"):
            encoding.encoding_kernel("native")


def _room_volume():
    shape = (31, 26, 21)  # a 3 x 2.5 x 2 m bound at 0.1 m
    bound = np.array([[0.0, 3.0], [0.0, 2.5], [0.0, 2.0]], np.float32)
    centres = np.stack(np.meshgrid(*[np.linspace(lo, hi, n) for (lo, hi), n in zip(bound, shape)], indexing="ij"), -1)
    sdf = np.min(np.concatenate([centres - bound[:, 0], bound[:, 1] - centres], -1), -1).astype(np.float32)  # walls
    unc = np.random.default_rng(0).uniform(0.01, 3.0, shape).astype(np.float32)
    return volumes_from_arrays(sdf, unc, bound, 0.1), bound


def _map_update_case():
    """A fresh mapper (its jitted update traces anew) with one keyframe: (mapper, update args)."""
    cfg = C.debug()
    mapper = make_mapper(dataclasses.replace(cfg.mapping, encoding_backend="auto"), cfg.camera, np.array([[-1.0, 3.0], [-1.0, 3.0], [-0.5, 2.5]]), capacity=2)
    key = jax.random.PRNGKey(0)
    n = mapper.n_pixels
    frame = Frame(c2w=jnp.eye(4), pixel_index=jnp.arange(n, dtype=jnp.int32), rgb=jnp.full((n, 3), 0.5), depth=jnp.full((n,), 1.5))
    return mapper, (mapper.add_keyframe(mapper.init(key), frame), key, frame, jnp.int32(2))


@pytest.mark.slow
def test_the_map_update_lowers_for_cuda(monkeypatch):
    monkeypatch.setattr(platform, "compile_platform", lambda: "gpu")
    mapper, args = _map_update_case()
    exported = export.export(mapper.update, platforms=("cuda",))(*args)
    assert exported.platforms == ("cuda",) and not _uses_native_target(exported.mlir_module())
    monkeypatch.undo()  # traced for the CPU, the same update takes the native kernel where it is built
    mapper, args = _map_update_case()
    assert _uses_native_target(mapper.update.lower(*args).as_text()) == native_encoding.available()


def test_the_goal_search_and_e_rrt_lower_for_cuda(on_gpu):
    vol, bound = _room_volume()
    cfg = dataclasses.replace(C.PlanningConfig(), top_k=32)
    goals = jnp.asarray(goal_space(bound, cfg))
    reachable = jnp.ones(vol.shape, bool)
    searched = export.export(goal_search, platforms=("cuda",))(vol, goals, reachable, jnp.ones(goals.shape[0], bool), cfg)
    planned = export.export(rrt.plan_with_retry, platforms=("cuda",))(jax.random.PRNGKey(0), vol, jnp.array([0.5, 0.5, 1.0]), jnp.array([2.5, 2.0, 1.0]), cfg)
    for exported in (searched, planned):
        assert exported.platforms == ("cuda",) and not _uses_native_target(exported.mlir_module())
