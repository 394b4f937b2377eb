"""Scenes: ``load(spec)`` turns a scene spec string into a ``Scene``.

Specs:
- ``procedural:<preset>[:<seed>[:<trait>,<trait>...]]`` with presets room, office, apartment
  (built in, no download) and real-scan traits open_ceiling, holes, open_side, noise, tilt
  (``narutojax.scenes.traits``);
- ``replica:<scene>`` (office0-4, room0-2) under the data root;
- ``mp3d:<scene>`` (habitat .glb / .obj) under the data root;
- a path to a ``.ply`` / ``.obj`` / ``.glb`` / ``.gltf`` file.

Every scene then goes through the same orientation (``narutojax.scenes.orient``): unit scale
(loaded files only), ``scene.up_axis`` (x, y, z or auto: gravity from the mesh), then
``scene.rotation``; the transform is recorded as ``Scene.to_world``.
"""

from __future__ import annotations

from narutojax.scenes.base import Scene, SceneError, check_bound, make_scene
from narutojax.scenes.loaders import load_mesh_file, load_mp3d, load_replica
from narutojax.scenes.orient import estimate_up, poses_to_input_frame, rotation_matrix, to_input_frame


def load(spec: str, config=None) -> Scene:
    """Load a scene. spec: see the module docstring; config: an optional ``SceneConfig``
    (data root, unit scale, up axis, rotation, explicit bound, margin). -> Scene.

    An explicit ``config.bound`` is in the world frame (after up axis and rotation).
    """
    from narutojax.config import SceneConfig
    from narutojax.scenes.orient import UP_AXES, orientation

    config = config or SceneConfig(spec=spec)
    if not isinstance(spec, str) or not spec.strip():
        raise SceneError(f"scene spec must be a non-empty string, got {spec!r}")
    if config.up_axis not in UP_AXES:
        raise SceneError(f"scene.up_axis must be one of {', '.join(UP_AXES)}, got {config.up_axis!r}")
    rotation_matrix(config.rotation, "scene.rotation")  # fail before any heavy work
    bound = config.bound or None
    kind, _, rest = spec.partition(":")
    if kind == "procedural":
        from narutojax.scenes.procedural import make_procedural, parse_spec

        preset, seed, traits = parse_spec(spec)
        orient = None
        if config.up_axis != "z" or len(config.rotation):

            def orient(vertices, faces):
                return orientation(vertices, faces, 1.0, config.up_axis, config.rotation, where="scene", align_walls=config.align_walls)

        scene = make_procedural(preset, seed, traits, orient=orient)
        return scene.with_bound(bound) if bound else scene
    options = dict(
        unit_scale=config.unit_scale, up_axis=config.up_axis, rotation=config.rotation, bound=bound, margin=config.bound_margin,
        align_walls=config.align_walls,
    )
    if kind == "replica":
        return load_replica(rest, config.data_root, **options)
    if kind == "mp3d":
        return load_mp3d(rest, config.data_root, **options)
    return load_mesh_file(spec, **options)


__all__ = [
    "Scene",
    "SceneError",
    "check_bound",
    "estimate_up",
    "load",
    "load_mesh_file",
    "load_mp3d",
    "load_replica",
    "make_scene",
    "poses_to_input_frame",
    "rotation_matrix",
    "to_input_frame",
]
