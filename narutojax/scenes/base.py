"""The ``Scene``: a coloured triangle mesh in metres, z up, with an axis-aligned bound.

A scene is host-side data (numpy); the simulator turns it into a MuJoCo model and the mapper
and planner only see its bound and the observations rendered from it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from narutojax.bounds import check_bound as _check_bound


class SceneError(ValueError):
    """A scene (file, preset or arrays) that cannot be used; the message names it and the problem."""


@dataclass(frozen=True, eq=False)
class Scene:
    """A triangle mesh with one colour source.

    vertices: (V, 3) float32 metres, z up; faces: (F, 3) int32;
    exactly one colour source is used, in this order of preference:
      texture (T_h, T_w, 3) float32 in [0, 1] with face_uvs (F, 3, 2) (u right, v up, in [0, 1]),
      vertex_colors (V, 3) float32 in [0, 1] (barycentric interpolation),
      face_colors (F, 3) float32 in [0, 1];
    bound: (3, 2) float32 [[xmin, xmax], [ymin, ymax], [zmin, zmax]] for mapping, volumes, planning;
    name: a label for reports;
    to_world: (4, 4) float64, the similarity transform that was applied to the input's vertices
      (unit scale, up axis, ``scene.rotation``): ``vertices = (to_world @ [v_input, 1])[:3]``;
      the identity for a scene used as generated or read. ``scenes.orient.to_input_frame`` and
      ``poses_to_input_frame`` undo it (export in the input's own frame).
    """

    vertices: np.ndarray
    faces: np.ndarray
    bound: np.ndarray
    name: str = "scene"
    vertex_colors: np.ndarray | None = None
    face_colors: np.ndarray | None = None
    texture: np.ndarray | None = None
    face_uvs: np.ndarray | None = None
    to_world: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def extent(self) -> np.ndarray:
        """Size of the bound per axis, (3,)."""
        return self.bound[:, 1] - self.bound[:, 0]

    @property
    def color_source(self) -> str:
        """Which colour source ``color_at`` uses: texture, vertex, face or none."""
        if self.texture is not None and self.face_uvs is not None:
            return "texture"
        if self.vertex_colors is not None:
            return "vertex"
        if self.face_colors is not None:
            return "face"
        return "none"

    def triangles(self) -> np.ndarray:
        """Corner positions, (F, 3, 3) float32."""
        return self.vertices[self.faces]

    def color_at(self, face_ids: np.ndarray, barycentric: np.ndarray) -> np.ndarray:
        """Surface colour at points given by face index and barycentric weights.

        face_ids: (N,) int; barycentric: (N, 3) weights of the face's 3 corners -> (N, 3) in [0, 1].
        """
        source = self.color_source
        if source == "texture":
            uv = np.einsum("nk,nkc->nc", barycentric, self.face_uvs[face_ids])
            h, w = self.texture.shape[:2]
            col = np.clip(np.floor((uv[:, 0] % 1.0) * w), 0, w - 1).astype(np.int64)
            row = np.clip(np.floor((1.0 - uv[:, 1] % 1.0) * h), 0, h - 1).astype(np.int64)
            return self.texture[row, col].astype(np.float32)
        if source == "vertex":
            corner = self.vertex_colors[self.faces[face_ids]]
            return np.einsum("nk,nkc->nc", barycentric, corner).astype(np.float32)
        if source == "face":
            return self.face_colors[face_ids].astype(np.float32)
        return np.full((len(face_ids), 3), 0.7, np.float32)

    def with_bound(self, bound) -> "Scene":
        """A copy with another bound (validated)."""
        return dataclasses.replace(self, bound=check_bound(bound, self.name))


def check_bound(bound, where: str) -> np.ndarray:
    """Validate a bound (``narutojax.bounds.check_bound``, raising SceneError). Returns float32 (3, 2)."""
    return _check_bound(bound, where, SceneError).astype(np.float32)


def make_scene(vertices, faces, name: str, bound=None, margin: float = 0.1, to_world=None, **colors) -> Scene:
    """Validate arrays and build a Scene; ``bound=None`` uses the mesh box plus ``margin``.

    vertices: (V, 3), faces: (F, 3); to_world: (4, 4) transform already applied to the input's
    vertices (None: identity); colors: vertex_colors / face_colors / texture + face_uvs.
    Raises SceneError naming ``name`` for empty meshes, NaN vertices, bad indices or colours.
    """
    vertices = np.asarray(vertices, dtype=np.float32)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise SceneError(f"{name}: vertices must have shape (V, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.shape[0] == 0:
        raise SceneError(f"{name}: the mesh has no triangles (faces shape {faces.shape})")
    if not np.all(np.isfinite(vertices)):
        bad = int(np.sum(~np.all(np.isfinite(vertices), axis=1)))
        raise SceneError(f"{name}: {bad} vertices have NaN or infinite coordinates")
    faces = faces.astype(np.int32)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise SceneError(f"{name}: face indices out of range [0, {len(vertices)})")
    out = {}
    for key, value in colors.items():
        if value is None:
            out[key] = None
            continue
        value = np.asarray(value, dtype=np.float32)
        if key != "face_uvs" and value.size and value.max() > 1.0 + 1e-6:
            value = value / 255.0
        if not np.all(np.isfinite(value)):
            raise SceneError(f"{name}: {key} has non-finite values")
        out[key] = value
    if out.get("vertex_colors") is not None and out["vertex_colors"].shape != (len(vertices), 3):
        raise SceneError(f"{name}: vertex_colors must be (V, 3), got {out['vertex_colors'].shape}")
    if out.get("face_colors") is not None and out["face_colors"].shape != (len(faces), 3):
        raise SceneError(f"{name}: face_colors must be (F, 3), got {out['face_colors'].shape}")
    if bound is None:
        lo, hi = vertices.min(axis=0) - margin, vertices.max(axis=0) + margin
        bound = np.stack([lo, hi], axis=1)
    to_world = np.eye(4) if to_world is None else np.array(to_world, dtype=np.float64)
    if to_world.shape != (4, 4) or not np.all(np.isfinite(to_world)):
        raise SceneError(f"{name}: to_world must be a finite (4, 4) transform, got shape {to_world.shape}")
    return Scene(vertices=vertices, faces=faces, bound=check_bound(bound, name), name=name, to_world=to_world, **out)
