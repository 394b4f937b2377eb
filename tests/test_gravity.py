"""Gravity from the mesh (``scene.up_axis=auto``, ``narutojax.scenes.gravity``) without trusting face
winding: procedural variants given upright, turned over, on their side, turned about the vertical and
tilted, the wall alignment, the flip, an ambiguous mesh refused by name, and no numpy warnings."""

import functools
import warnings

import numpy as np
import pytest

from narutojax import scenes
from narutojax.config import SceneConfig
from narutojax.planning.box_scenes import box_room
from narutojax.scenes import SceneError, gravity, orient
from narutojax.scenes.orient import euler_matrix, orientation
from narutojax.scenes.procedural import make_procedural

# (name, input rotation of the upright layout): upright, on its side both ways, upside down, turned
# about the vertical by a non-right angle, and tilted 10-25 degrees about a seeded horizontal axis
TURNS = {
    "upright": (0.0, 0.0, 0.0),
    "x90": (90.0, 0.0, 0.0),
    "y-90": (0.0, -90.0, 0.0),
    "x180": (180.0, 0.0, 0.0),
    "yaw37": (0.0, 0.0, 37.0),
    "tilt": None,
}
VARIANTS = [
    ("room", 0, ()),
    ("room", 1, ("open_ceiling", "holes")),
    ("room", 2, ("open_side", "noise")),
    ("office", 0, ("wall_heavy",)),
    ("office", 1, ("sealed_space", "holes")),
    ("apartment", 0, ("open_ceiling",)),
    ("room", 3, ("wall_heavy", "open_side")),
]
FAST_CASES = [("room", 0, (), "x180"), ("room", 1, ("open_ceiling", "holes"), "tilt"), ("office", 0, ("wall_heavy",), "x90")]


@functools.lru_cache(maxsize=None)
def upright_mesh(preset, seed, traits):
    scene = make_procedural(preset, seed, traits)
    return np.asarray(scene.vertices, np.float64), np.asarray(scene.faces)


def turn_matrix(name, preset, seed):
    if TURNS[name] is not None:
        return euler_matrix(TURNS[name])
    rng = np.random.default_rng([seed, len(preset)])
    return euler_matrix([rng.uniform(10.0, 25.0), 0.0, rng.uniform(0.0, 360.0)]) @ euler_matrix([0.0, 0.0, rng.uniform(0.0, 360.0)])


def oriented_errors(preset, seed, traits, turn):
    """Turn the upright layout by ``turn``, wind every face at random, run up_axis=auto (numpy warnings
    raised as errors) -> (floor error deg, wall error deg: the layout's x axis off the nearest world axis)."""
    vertices, faces = upright_mesh(preset, seed, traits)
    rot = turn_matrix(turn, preset, seed)
    flip = np.random.default_rng(seed + 7).random(len(faces)) < 0.5
    wound = faces.copy()
    wound[flip] = wound[flip][:, [0, 2, 1]]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        to_world = orientation(vertices @ rot.T, wound, up_axis="auto")[:3, :3]
    layout_to_world = to_world @ rot
    floor = float(np.degrees(np.arccos(np.clip(layout_to_world[2, 2], -1.0, 1.0))))
    x_axis = layout_to_world @ [1.0, 0.0, 0.0]
    yaw = float(np.degrees(np.arctan2(x_axis[1], x_axis[0])))
    return floor, abs((yaw + 45.0) % 90.0 - 45.0)


@pytest.mark.parametrize("preset,seed,traits,turn", FAST_CASES)
@pytest.mark.slow
def test_up_axis_auto_on_turned_randomly_wound_variants(preset, seed, traits, turn):
    floor, walls = oriented_errors(preset, seed, traits, turn)
    assert floor < 2.0 and walls < 2.0, f"{preset}:{seed}:{traits} {turn}: floor off by {floor:.2f} deg, walls by {walls:.2f} deg"


@pytest.mark.integration
def test_up_axis_auto_on_every_variant_and_turn():
    """42 cases: 7 variants (every trait but tilt and yaw, which are turns of their own) x 6 turns."""
    failures = []
    for preset, seed, traits in VARIANTS:
        for turn in TURNS:
            floor, walls = oriented_errors(preset, seed, traits, turn)
            if not (floor < 2.0 and walls < 2.0):
                failures.append(f"{preset}:{seed}:{','.join(traits)} {turn}: floor {floor:.2f} deg, walls {walls:.2f} deg")
    assert not failures, "\n".join(failures)


def test_the_tilt_and_yaw_traits_are_undone_by_auto():
    scene = scenes.load("procedural:room:2:yaw,noise", SceneConfig(up_axis="auto"))
    from narutojax.scenes.layout_space import layout_frame

    layout_to_world = layout_frame(scene)[:3, :3]
    assert layout_to_world[2, 2] > np.cos(np.radians(0.5))
    x_axis = layout_to_world @ [1.0, 0.0, 0.0]
    yaw = np.degrees(np.arctan2(x_axis[1], x_axis[0]))
    assert abs((yaw + 45.0) % 90.0 - 45.0) < 0.5


@pytest.mark.slow
def test_an_upright_aligned_scene_is_left_as_it_is():
    assert np.allclose(scenes.load("procedural:office:0", SceneConfig(up_axis="auto")).to_world, np.eye(4), atol=1e-9)
    vertices, faces = upright_mesh("room", 0, ())
    estimate = gravity.estimate_up(vertices, faces)
    assert estimate.reason == "input +z" and estimate.score > gravity.PRIOR_MARGIN * estimate.runner_up
    assert "chosen up" in estimate.describe() and "runner-up up" in estimate.describe()


def test_face_winding_does_not_change_the_estimate():
    vertices, faces = upright_mesh("room", 1, ("open_ceiling", "holes"))
    flipped = faces[:, [0, 2, 1]]
    a, b = gravity.estimate_up(vertices, faces), gravity.estimate_up(vertices, flipped)
    np.testing.assert_allclose(a.up, b.up, atol=1e-12)
    assert a.score == pytest.approx(b.score, rel=1e-12)


def test_the_score_is_antisymmetric_and_counts_what_stands_on_the_floor():
    # a 4 x 4 x 3 m room with a 1 x 1 x 0.5 m block on the floor: 1 m^2 of top within 1 m of the floor
    vertices, faces, _ = box_room(size=(4.0, 4.0, 3.0), furniture=[((1.0, 1.0, 0.0), (2.0, 2.0, 0.5))])
    tri, normals, areas = gravity.face_data(vertices, faces)
    up, down = gravity.evaluate([0, 0, 1.0], tri, normals, areas), gravity.evaluate([0, 0, -1.0], tri, normals, areas)
    assert up.support == pytest.approx(1.0, abs=1e-6) and down.support == pytest.approx(-1.0, abs=1e-6)
    # clutter: the block's 4 sides (4 x 0.45 m^2 inside the slab) against nothing below the ceiling
    assert up.clutter == pytest.approx(-down.clutter) and up.clutter > 1.5
    # box_room keeps the whole floor and the block its bottom face, both in the floor plane
    assert up.floor_area == pytest.approx(16.0 + 1.0, abs=1e-6) and up.top_height - up.floor_height == pytest.approx(3.0)


def test_an_ambiguous_mesh_is_refused_naming_both_candidates():
    # the same block against the floor and against the x = 0 wall; tilted so no input axis is aligned
    block = [((1.5, 1.5, 0.0), (2.5, 2.5, 0.5)), ((0.0, 1.5, 1.25), (0.5, 2.5, 2.25))]
    vertices, faces, _ = box_room(size=(4.0, 4.0, 4.0), furniture=block)
    tilted = vertices @ euler_matrix([12.0, 17.0, 0.0]).T
    with pytest.raises(SceneError, match=r"scene.up_axis=auto: ambiguous gravity: up .* or up .*; set scene.up_axis=x\|y\|z"):
        gravity.estimate_up(tilted, faces)


def test_a_mesh_with_nothing_standing_anywhere_is_refused():
    vertices, faces, _ = box_room(size=(4.0, 4.0, 3.0))
    with pytest.raises(SceneError, match="found no floor"):
        gravity.estimate_up(vertices, faces)


def test_a_flip_turns_half_a_turn_about_the_input_x_axis():
    np.testing.assert_allclose(gravity.up_rotation([0.0, 0.0, -1.0]), np.diag([1.0, -1.0, -1.0]))
    for up in ([0.0, 1.0, 0.0], [0.3, -0.2, 0.9], [0.0, 0.0, 1.0]):
        up = np.asarray(up) / np.linalg.norm(up)
        rot = gravity.up_rotation(up)
        np.testing.assert_allclose(rot @ up, [0.0, 0.0, 1.0], atol=1e-12)
        np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
        # the smallest rotation: its axis is perpendicular to both up and +z
        angle = np.arccos(np.clip((np.trace(rot) - 1) / 2, -1, 1))
        assert angle == pytest.approx(np.arccos(up[2]), abs=1e-9)


@pytest.mark.parametrize("angle,want", [(30.0, -30.0), (80.0, 10.0), (-44.0, 44.0), (0.0, 0.0)])
def test_wall_yaw_against_hand_turned_walls(angle, want):
    vertices, faces, _ = box_room(size=(5.0, 3.0, 2.5), furniture=[((1.0, 1.0, 0.0), (2.0, 1.6, 0.8))])
    turned = vertices @ euler_matrix([0.0, 0.0, angle]).T
    assert np.degrees(gravity.wall_yaw(turned, faces)) == pytest.approx(want, abs=1e-6)


def test_plane_axes_are_the_room_axes_whatever_the_winding():
    vertices, faces = upright_mesh("room", 0, ())
    _, normals, areas = gravity.face_data(vertices, faces)
    axes = gravity.plane_axes(normals, areas)
    flipped = gravity.plane_axes(-normals, areas)
    np.testing.assert_allclose(np.abs(axes), np.abs(flipped), atol=1e-12)
    for k in range(3):  # x, y and z are among them, each to within a hundredth of a degree
        assert np.degrees(np.arccos(np.abs(axes @ np.eye(3)[k]).max())) < 0.01


@pytest.mark.slow
def test_scene_command_words_name_the_applied_up():
    scene = scenes.load("procedural:room:1:tilt", SceneConfig(up_axis="auto"))
    assert "deg from input +z" in orient.describe(scene.to_world, "auto")
