"""Checks that need a GPU (``make gpu-check`` runs them on a machine with one; skipped elsewhere): the
map update on the GPU agrees with the CPU's, and a short active run completes there with its host
calls through ``io_callback``."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from narutojax import config as C

HAS_GPU = any(d.platform in ("gpu", "cuda", "rocm") for d in jax.devices())
pytestmark = [pytest.mark.gpu, pytest.mark.skipif(not HAS_GPU, reason="needs a GPU (make gpu-check on a machine with one)")]


def test_the_map_update_on_the_gpu_agrees_with_the_cpu():
    from narutojax.mapping.bench import synthetic_frame
    from narutojax.mapping.mapper import make_mapper

    cfg = C.debug()
    mapping = C.override(cfg, ["mapping.encoding_backend=xla"]).mapping
    losses = {}
    for device in (jax.devices("cpu")[0], jax.devices()[0]):
        with jax.default_device(device):
            mapper = make_mapper(mapping, cfg.camera, ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)), capacity=4)
            key = jax.random.PRNGKey(0)
            state = mapper.add_keyframe(mapper.init(key), synthetic_frame(key, mapper))
            state, metrics = mapper.update(state, key, synthetic_frame(jax.random.fold_in(key, 1), mapper), 5)
            losses[device.platform] = float(metrics["loss"])
    cpu, gpu = losses["cpu"], [v for k, v in losses.items() if k != "cpu"][0]
    assert np.isfinite(gpu) and abs(gpu - cpu) <= 1e-3 * max(abs(cpu), 1e-6)


def test_a_short_run_completes_on_the_gpu_with_host_calls_through_io_callback(tmp_path):
    from narutojax import platform, runner

    assert not platform.native_ok()  # off the CPU: no CPU-only FFI target in the traced programs
    cfg = C.override(C.debug(), ["loop.steps=10", "loop.chunk=5", "loop.eval_points=3000"])
    result = runner.run(cfg, tmp_path, progress=False)
    assert result.metrics["steps"] == 10 and np.isfinite(result.metrics["completion_ratio"]) and result.metrics["gt_collisions"] == 0
    assert jnp.asarray(result.records["pose"]).shape == (10, 4, 4)
