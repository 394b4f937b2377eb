"""Scene loading: formats, colour sources, dataset layouts, and one clear error per bad input."""

import numpy as np
import pytest
import trimesh
from PIL import Image

from narutojax import scenes
from narutojax.config import SceneConfig
from narutojax.scenes import SceneError


def box_mesh():
    mesh = trimesh.creation.box((2.0, 1.0, 0.5))
    mesh.invert()
    return mesh


def test_ply_vertex_colours_and_unit_scale(tmp_path):
    mesh = box_mesh()
    mesh.visual.vertex_colors = np.tile([[255, 0, 0, 255]], (len(mesh.vertices), 1)).astype(np.uint8)
    mesh.export(tmp_path / "m.ply")
    scene = scenes.load(str(tmp_path / "m.ply"), SceneConfig(unit_scale=0.5))
    assert scene.color_source == "vertex"
    np.testing.assert_allclose(scene.vertex_colors[0], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(scene.vertices.max(axis=0), [0.5, 0.25, 0.125], atol=1e-6)
    np.testing.assert_allclose(scene.bound[:, 1], [0.6, 0.35, 0.225], atol=1e-6)  # box + 0.1 m margin


def test_obj_face_colours_and_up_axis(tmp_path):
    mesh = box_mesh()
    colors = np.zeros((len(mesh.faces), 4), np.uint8)
    colors[:, 1] = 255
    colors[:, 3] = 255
    mesh.visual.face_colors = colors
    mesh.export(tmp_path / "m.ply")  # PLY keeps face colours; OBJ below checks the up axis
    scene = scenes.load(str(tmp_path / "m.ply"))
    assert scene.color_source == "face"
    np.testing.assert_allclose(scene.face_colors[:, 1], 1.0)
    trimesh.creation.box((2.0, 1.0, 0.5)).export(tmp_path / "m.obj")
    yup = scenes.load(str(tmp_path / "m.obj"), SceneConfig(up_axis="y"))
    # y up -> z up: the 1.0 m y extent becomes the z extent
    np.testing.assert_allclose(yup.vertices.max(axis=0) - yup.vertices.min(axis=0), [2.0, 0.5, 1.0], atol=1e-6)


def test_glb_texture_lookup(tmp_path):
    mesh = trimesh.creation.box((1.0, 1.0, 1.0))
    image = np.zeros((4, 4, 3), np.uint8)
    image[:, :2] = (255, 0, 0)
    image[:, 2:] = (0, 0, 255)
    uv = np.column_stack([(mesh.vertices[:, 0] > 0) * 0.9 + 0.05, np.full(len(mesh.vertices), 0.5)])
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=Image.fromarray(image))
    mesh.export(tmp_path / "m.glb")
    scene = scenes.load(str(tmp_path / "m.glb"))
    assert scene.color_source == "texture"
    # the face of x = +0.5 has all its corners at u = 0.95 -> blue; x = -0.5 at u = 0.05 -> red
    centres = scene.triangles().mean(axis=1)
    plus = np.nonzero(centres[:, 0] > 0.49)[0]
    minus = np.nonzero(centres[:, 0] < -0.49)[0]
    bary = np.full((len(plus), 3), 1 / 3)
    np.testing.assert_allclose(scene.color_at(plus, bary), [[0, 0, 1]] * len(plus), atol=1e-6)
    np.testing.assert_allclose(scene.color_at(minus, bary[: len(minus)]), [[1, 0, 0]] * len(minus), atol=1e-6)


@pytest.mark.parametrize("layout", ["nice_slam", "replica_v1"])
def test_replica_layouts_and_preset_bound(tmp_path, layout):
    path = tmp_path / "office0_mesh.ply" if layout == "nice_slam" else tmp_path / "office_0" / "mesh.ply"
    path.parent.mkdir(exist_ok=True)
    box_mesh().export(path)
    scene = scenes.load("replica:office0", SceneConfig(data_root=str(tmp_path)))
    assert scene.name == "replica:office0"
    np.testing.assert_allclose(scene.bound, [[-2.2, 2.6], [-3.4, 2.1], [-1.4, 2.0]], atol=1e-6)


def test_mp3d_layout(tmp_path, monkeypatch):
    (tmp_path / "mp3d" / "abc").mkdir(parents=True)
    box_mesh().export(tmp_path / "mp3d" / "abc" / "abc.glb")
    monkeypatch.setenv("NARUTOJAX_DATA", str(tmp_path))
    scene = scenes.load("mp3d:abc")
    assert scene.name == "mp3d:abc" and scene.n_faces == 12


def test_missing_dataset_names_expected_files(tmp_path):
    with pytest.raises(SceneError, match=r"replica:room1: no mesh found under data root .*room1_mesh.ply"):
        scenes.load("replica:room1", SceneConfig(data_root=str(tmp_path)))
    with pytest.raises(SceneError, match=r"mp3d:xyz: no mesh found .*xyz.glb"):
        scenes.load("mp3d:xyz", SceneConfig(data_root=str(tmp_path)))


def test_bad_inputs_have_clear_errors(tmp_path):
    with pytest.raises(SceneError, match=r"nope.ply: file not found"):
        scenes.load(str(tmp_path / "nope.ply"))
    (tmp_path / "empty.ply").write_bytes(b"")
    with pytest.raises(SceneError, match=r"empty.ply: file is empty"):
        scenes.load(str(tmp_path / "empty.ply"))
    box_mesh().export(tmp_path / "full.ply")
    data = (tmp_path / "full.ply").read_bytes()
    (tmp_path / "cut.ply").write_bytes(data[: len(data) - 40])
    with pytest.raises(SceneError, match=r"cut.ply: (truncated PLY|could not be read)"):
        scenes.load(str(tmp_path / "cut.ply"))
    (tmp_path / "noheader.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 3\n")
    with pytest.raises(SceneError, match=r"noheader.ply: PLY header has no end_header"):
        scenes.load(str(tmp_path / "noheader.ply"))
    (tmp_path / "junk.ply").write_bytes(b"hello world")
    with pytest.raises(SceneError, match=r"junk.ply: not a PLY file"):
        scenes.load(str(tmp_path / "junk.ply"))
    points = trimesh.PointCloud(np.random.default_rng(0).random((10, 3)))
    trimesh.Scene(points).export(tmp_path / "points.glb")
    with pytest.raises(SceneError, match=r"points.glb: (contains no triangles|could not be read)"):
        scenes.load(str(tmp_path / "points.glb"))
    (tmp_path / "m.stl").write_bytes(b"solid x")
    with pytest.raises(SceneError, match=r"m.stl: unsupported mesh format"):
        scenes.load(str(tmp_path / "m.stl"))
    with pytest.raises(SceneError, match=r"unknown procedural preset 'castle'"):
        scenes.load("procedural:castle")
    with pytest.raises(SceneError, match=r"seed 'x' is not an integer"):
        scenes.load("procedural:room:x")


def test_nan_vertices_and_empty_bound(tmp_path):
    ply = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
    ply += "element face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\nnan 1 0\n0 0 1\n3 0 1 2\n"
    (tmp_path / "nan.ply").write_text(ply)
    with pytest.raises(SceneError, match=r"nan.ply: 1 vertices have NaN"):
        scenes.load(str(tmp_path / "nan.ply"))
    box_mesh().export(tmp_path / "box.ply")
    with pytest.raises(SceneError, match=r"box.ply: bound is empty"):
        scenes.load(str(tmp_path / "box.ply"), SceneConfig(bound=((0, 1), (2, 2), (0, 1))))
    with pytest.raises(SceneError, match=r"bound must be"):
        scenes.check_bound([[0, 1], [0, 1]], "x")
