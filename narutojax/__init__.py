"""narutojax: NARUTO neural active 3D reconstruction in JAX.

The public entry points are imported lazily (PEP 562), so ``import narutojax`` is cheap and loads
neither jax nor mujoco; each name is imported the first time it is used:

- ``config`` (module) and its presets ``replica(scene)``, ``mp3d(scene)``, ``demo()``, ``debug()``;
- ``scenes`` (module) and ``load_scene(spec, config=None) -> Scene`` (= ``scenes.load``);
- ``Sensor(scene, camera_cfg)``: the MuJoCo RGB-D sensor;
- ``run(config, out_dir=None, ...) -> RunResult``: a whole active reconstruction run;
- ``evaluate(recon, scene, poses, camera, ...) -> dict``: the paper's metrics;
- component factories ``make_mapper``, ``make_field``, ``make_loop``, ``make_planner``,
  ``make_volumes`` for ablations (swap a part, jit it, vmap it).
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

# public name -> (module, attribute); attribute None: the module itself
_LAZY = {
    "config": ("narutojax.config", None),
    "replica": ("narutojax.config", "replica"),
    "mp3d": ("narutojax.config", "mp3d"),
    "demo": ("narutojax.config", "demo"),
    "debug": ("narutojax.config", "debug"),
    "scenes": ("narutojax.scenes", None),
    "load_scene": ("narutojax.scenes", "load"),
    "Sensor": ("narutojax.sim", "Sensor"),
    "run": ("narutojax.runner", "run"),
    "RunResult": ("narutojax.runner", "RunResult"),
    "evaluate": ("narutojax.eval.evaluate", "evaluate"),
    "make_mapper": ("narutojax.mapping.mapper", "make_mapper"),
    "make_field": ("narutojax.mapping.field", "make_field"),
    "make_loop": ("narutojax.loop", "make_loop"),
    "make_planner": ("narutojax.planning.planner", "make_planner"),
    "make_volumes": ("narutojax.planning.volumes", "make_volumes"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    """Import a public entry point on first use (PEP 562) and cache it in the package namespace."""
    if name not in _LAZY:
        raise AttributeError(f"module 'narutojax' has no attribute {name!r}")
    module_name, attribute = _LAZY[name]
    module = importlib.import_module(module_name)
    value = module if attribute is None else getattr(module, attribute)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The package's attributes plus the lazy public names."""
    return sorted(set(globals()) | set(__all__))
