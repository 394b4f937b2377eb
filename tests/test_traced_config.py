"""Traced config fields (config.TRACED_FIELDS): a sweep over a loss weight compiles the active loop once,
each value reaches the loss, and a run on the reused loop equals a fresh run of its config."""

import collections
import dataclasses

import jax
import numpy as np
import pytest

from narutojax import config as C
from narutojax import runner

W_SDF = (1000.0, 300.0)

_LOWERED: collections.Counter | None = None  # function name -> lowerings to MLIR while recording


def _on_event(event: str, duration: float, **kwargs) -> None:
    if _LOWERED is not None and event == "/jax/core/compile/jaxpr_to_mlir_module_duration":
        _LOWERED[str(kwargs.get("fun_name", ""))] += 1


jax.monitoring.register_event_duration_secs_listener(_on_event)


def lowered(name: str) -> int:
    """Lowerings recorded so far of jitted functions called ``name`` (``jit(name)``)."""
    return sum(n for fun, n in _LOWERED.items() if fun in (name, f"jit({name})", f"jit_{name}"))


def tiny(w_sdf: float) -> C.Config:
    cfg = C.debug()
    return dataclasses.replace(
        cfg,
        mapping=dataclasses.replace(cfg.mapping, w_sdf=w_sdf),
        loop=dataclasses.replace(cfg.loop, steps=5, chunk=5, checkpoint_every=0, eval_points=2000),
    )


@pytest.fixture()
def recording(monkeypatch):
    """Lowerings counted from here on (a lowering to MLIR precedes every compile and every persistent
    cache lookup, so the cache may stay on), an empty loop cache."""
    global _LOWERED
    monkeypatch.setattr(runner, "_LOOPS", {})
    _LOWERED = collections.Counter()
    yield
    _LOWERED = None
    close_loops()


def close_loops() -> None:
    """Close the cached loops' simulators and empty the cache."""
    for loop in runner._LOOPS.values():
        loop.host.sensor.close()
    runner._LOOPS.clear()


def test_untraced_key_ignores_only_traced_fields():
    a, b = tiny(1000.0), tiny(300.0)
    assert a != b and C.untraced(a) == C.untraced(b) and hash(C.untraced(a)) == hash(C.untraced(b))
    other = dataclasses.replace(a, mapping=dataclasses.replace(a.mapping, n_rays=128))
    assert C.untraced(other) != C.untraced(a)
    assert C.traced_values(b)["mapping"]["w_sdf"] == 300.0
    with pytest.raises(ValueError, match="n_rays are not traced"):
        C.with_traced(a.mapping, {"n_rays": 3})
    for section, names in C.TRACED_FIELDS.items():
        section_cfg = getattr(a, section)
        for name in names:
            assert isinstance(getattr(section_cfg, name), float), f"{section}.{name}"


@pytest.mark.integration
def test_a_loss_weight_sweep_compiles_the_loop_once(recording):
    results = [runner.run(tiny(w), None, progress=False) for w in W_SDF]
    assert lowered("run_chunk") == 1, dict(_LOWERED)
    assert lowered("update") == 1, dict(_LOWERED)  # the first-frame (and timing) map update
    assert lowered("refresh_volumes") == 1, dict(_LOWERED)
    losses = [r.records["map_loss"][-1] for r in results]
    assert len(set(map(float, losses))) == len(W_SDF), losses  # the weight reaches the loss
    assert not np.array_equal(results[0].records["uncertainty_sum"], results[1].records["uncertainty_sum"])  # and the map

    close_loops()  # a fresh loop built from the second value's own config
    fresh = runner.run(tiny(W_SDF[1]), None, progress=False)
    assert lowered("run_chunk") == 2
    np.testing.assert_array_equal(fresh.poses, results[1].poses)
    for name, values in fresh.records.items():
        np.testing.assert_array_equal(values, results[1].records[name], err_msg=name)
    assert fresh.metrics["accuracy_cm"] == results[1].metrics["accuracy_cm"]
