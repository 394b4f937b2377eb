"""Mesh file loaders: PLY / OBJ / GLB / glTF with vertex colours, face colours or UV textures,
and the Replica and Matterport3D (habitat) dataset layouts.

Every failure is a ``SceneError`` that names the path and what was expected, raised before any
heavy work (the simulator and the mapper never see a bad mesh).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from narutojax.scenes.base import Scene, SceneError, make_scene
from narutojax.scenes.orient import UP_AXES, UP_ROTATIONS, apply_transform, orientation, rotation_matrix

MESH_SUFFIXES = (".ply", ".obj", ".glb", ".gltf")

# Mapping / marching-cubes bounds of the reference implementation (SPEC section 3).
REPLICA_BOUNDS = {
    "office0": ((-2.2, 2.6), (-3.4, 2.1), (-1.4, 2.0)),
    "room0": ((-1.0, 7.0), (-1.3, 3.7), (-1.7, 1.4)),
}
REPLICA_SCENES = ("office0", "office1", "office2", "office3", "office4", "room0", "room1", "room2")

_UP_ROTATIONS = UP_ROTATIONS  # kept for callers of the old name


def data_root(explicit: str = "") -> Path:
    """The dataset root: ``explicit``, else ``$NARUTOJAX_DATA``, else ``./data``."""
    return Path(explicit or os.environ.get("NARUTOJAX_DATA", "") or "data")


def _check_ply_header(path: Path) -> dict[str, int]:
    """Parse a PLY header's element counts; raise SceneError if the file is not a PLY."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    if not head.startswith(b"ply"):
        raise SceneError(f"{path}: not a PLY file (no 'ply' magic line); expected a triangle mesh")
    end = head.find(b"end_header")
    if end < 0:
        raise SceneError(f"{path}: PLY header has no end_header line (truncated or corrupt file)")
    counts = {}
    for line in head[:end].decode("ascii", errors="replace").splitlines():
        match = re.match(r"element\s+(\w+)\s+(\d+)", line.strip())
        if match:
            counts[match.group(1)] = int(match.group(2))
    return counts


def load_mesh_file(
    path, name: str | None = None, unit_scale: float = 1.0, up_axis: str = "z", bound=None, margin: float = 0.1, rotation=(),
    align_walls: bool = True,
) -> Scene:
    """Load a triangle mesh file as a Scene.

    path: .ply / .obj / .glb / .gltf; unit_scale multiplies coordinates (to metres); up_axis
    (x, y or z, or auto: gravity from the mesh, ``gravity.estimate_up``, then with ``align_walls``
    the turn about the vertical that lines the walls up with x and y) is rotated to z, then
    ``rotation`` (``orient.rotation_matrix``: 3 extrinsic x-y-z Euler angles in degrees or a 3x3
    matrix) is applied; the transform is the Scene's ``to_world``. bound: (3, 2) in the world
    frame, or None for the mesh box plus ``margin``.
    Colour: UV texture if present, else vertex colours, else face colours.
    """
    import trimesh

    path = Path(path)
    label = name or str(path)
    if up_axis not in UP_AXES:
        raise SceneError(f"{path}: scene.up_axis must be one of {', '.join(UP_AXES)}, got {up_axis!r}")
    if not np.isfinite(unit_scale) or unit_scale <= 0:
        raise SceneError(f"{path}: scene.unit_scale must be a positive number, got {unit_scale!r}")
    rotation_matrix(rotation, f"{path}: scene.rotation")
    if not path.exists():
        raise SceneError(f"{path}: file not found; expected a mesh file ({', '.join(MESH_SUFFIXES)})")
    if not path.is_file():
        raise SceneError(f"{path}: is not a file; expected a mesh file ({', '.join(MESH_SUFFIXES)})")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise SceneError(f"{path}: unsupported mesh format {suffix!r}; expected one of {', '.join(MESH_SUFFIXES)}")
    if path.stat().st_size == 0:
        raise SceneError(f"{path}: file is empty; expected a triangle mesh")
    header = _check_ply_header(path) if suffix == ".ply" else {}
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as err:  # trimesh raises many types for corrupt files
        raise SceneError(f"{path}: could not be read as a {suffix[1:].upper()} mesh ({type(err).__name__}: {err})") from err
    if isinstance(loaded, list) or not hasattr(loaded, "faces") or len(getattr(loaded, "faces", [])) == 0:
        raise SceneError(f"{path}: contains no triangles; expected a triangle mesh")
    mesh = loaded
    if header:
        if header.get("vertex", len(mesh.vertices)) != len(mesh.vertices) or header.get("face", len(mesh.faces)) > len(mesh.faces):
            raise SceneError(
                f"{path}: truncated PLY: header declares {header.get('vertex')} vertices / {header.get('face')} faces, "
                f"read {len(mesh.vertices)} / {len(mesh.faces)}"
            )
    faces = np.asarray(mesh.faces)
    raw = np.asarray(mesh.vertices, dtype=np.float64)
    if not np.all(np.isfinite(raw)):
        return make_scene(raw, faces, name=label, bound=bound, margin=margin)  # raises, naming the bad vertices
    to_world = orientation(raw, faces, unit_scale, up_axis, rotation, where=f"{path}: scene", align_walls=align_walls)
    colors = _colors_of(mesh)
    return make_scene(apply_transform(raw, to_world), faces, name=label, bound=bound, margin=margin, to_world=to_world, **colors)


def _colors_of(mesh) -> dict:
    """Colour source of a trimesh mesh: texture + face UVs, vertex colours or face colours."""
    visual = mesh.visual
    kind = getattr(visual, "kind", None)
    if kind == "texture":
        uv = getattr(visual, "uv", None)
        image = _texture_image(visual)
        if uv is not None and image is not None and len(uv) == len(mesh.vertices):
            return {"texture": image, "face_uvs": np.asarray(uv, np.float64)[np.asarray(mesh.faces)]}
        try:
            visual = visual.to_color()
            kind = visual.kind
        except Exception:
            return {}
    if kind == "vertex":
        return {"vertex_colors": np.asarray(visual.vertex_colors)[:, :3].astype(np.float32) / 255.0}
    if kind == "face":
        return {"face_colors": np.asarray(visual.face_colors)[:, :3].astype(np.float32) / 255.0}
    return {}


def _texture_image(visual) -> np.ndarray | None:
    material = getattr(visual, "material", None)
    image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    arr = np.asarray(image.convert("RGB"), dtype=np.float32) / 255.0
    return arr


def replica_path(scene: str, root: Path) -> Path:
    """Find a Replica mesh: ``<root>/<scene>_mesh.ply`` (iMAP / NICE-SLAM release) or
    ``<root>/<scene_with_underscore>/mesh.ply`` (replica_v1); also under ``<root>/Replica``."""
    underscored = re.sub(r"^([a-z]+)(\d+)$", r"\1_\2", scene)
    candidates = []
    for base in (root, root / "Replica", root / "replica", root / "replica_v1"):
        candidates += [base / f"{scene}_mesh.ply", base / underscored / "mesh.ply", base / scene / "mesh.ply"]
    for cand in candidates:
        if cand.is_file():
            return cand
    shown = ", ".join(str(c) for c in candidates[:2])
    raise SceneError(
        f"replica:{scene}: no mesh found under data root {root}; expected {shown} "
        f"(set --data-root or NARUTOJAX_DATA; scenes: {', '.join(REPLICA_SCENES)})"
    )


def load_replica(scene: str, root: str = "", **options) -> Scene:
    """A Replica scene with the reference bound where SPEC gives one (office0, room0).

    The reference bound is in the release's frame: it is used only while the mesh keeps that
    frame (up_axis z, no rotation); otherwise the bound is the mesh box plus the margin.
    """
    path = replica_path(scene, data_root(root))
    same_frame = options.get("up_axis", "z") == "z" and not len(options.get("rotation", ()) or ())
    bound = options.pop("bound", None) or (REPLICA_BOUNDS.get(scene) if same_frame else None)
    return load_mesh_file(path, name=f"replica:{scene}", bound=bound, **options)


def mp3d_path(scene: str, root: Path) -> Path:
    """Find a Matterport3D habitat mesh: ``<root>/[mp3d/]<id>/<id>.glb`` (or ``.obj``)."""
    candidates = []
    for base in (root, root / "mp3d", root / "matterport3d", root / "scene_datasets" / "mp3d"):
        for ext in (".glb", ".obj", ".ply"):
            candidates.append(base / scene / f"{scene}{ext}")
    for cand in candidates:
        if cand.is_file():
            return cand
    raise SceneError(
        f"mp3d:{scene}: no mesh found under data root {root}; expected {candidates[0]} or {candidates[3]} "
        "(habitat .glb / .obj; set --data-root or NARUTOJAX_DATA)"
    )


def load_mp3d(scene: str, root: str = "", **options) -> Scene:
    """A Matterport3D habitat scene (z up as released; pass up_axis to change)."""
    path = mp3d_path(scene, data_root(root))
    return load_mesh_file(path, name=f"mp3d:{scene}", **options)
