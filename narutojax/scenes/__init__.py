"""Scenes: ``load(spec)`` turns a scene spec string into a ``Scene``.

Specs:
- ``procedural:<preset>[:<seed>]`` with presets room, office, apartment (built in, no download);
- ``replica:<scene>`` (office0-4, room0-2) under the data root;
- ``mp3d:<scene>`` (habitat .glb / .obj) under the data root;
- a path to a ``.ply`` / ``.obj`` / ``.glb`` / ``.gltf`` file.
"""

from __future__ import annotations

from narutojax.scenes.base import Scene, SceneError, check_bound, make_scene
from narutojax.scenes.loaders import load_mesh_file, load_mp3d, load_replica


def load(spec: str, config=None) -> Scene:
    """Load a scene. spec: see the module docstring; config: an optional ``SceneConfig``
    (data root, unit scale, up axis, explicit bound, margin). -> Scene."""
    from narutojax.config import SceneConfig

    config = config or SceneConfig(spec=spec)
    if not isinstance(spec, str) or not spec.strip():
        raise SceneError(f"scene spec must be a non-empty string, got {spec!r}")
    bound = config.bound or None
    kind, _, rest = spec.partition(":")
    if kind == "procedural":
        from narutojax.scenes.procedural import make_procedural

        preset, _, seed_text = rest.partition(":")
        try:
            seed = int(seed_text) if seed_text else 0
        except ValueError:
            raise SceneError(f"scene spec {spec!r}: seed {seed_text!r} is not an integer") from None
        scene = make_procedural(preset, seed)
        return scene.with_bound(bound) if bound else scene
    options = dict(unit_scale=config.unit_scale, up_axis=config.up_axis, bound=bound, margin=config.bound_margin)
    if kind == "replica":
        return load_replica(rest, config.data_root, **options)
    if kind == "mp3d":
        return load_mp3d(rest, config.data_root, **options)
    return load_mesh_file(spec, **options)


__all__ = ["Scene", "SceneError", "check_bound", "load", "load_mesh_file", "load_mp3d", "load_replica", "make_scene"]
