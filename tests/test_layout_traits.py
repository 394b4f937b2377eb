"""The real-scan traits appended in the second round: wall_heavy, random_winding, sealed_space, yaw."""

import numpy as np
import pytest

from narutojax import scenes
from narutojax.scenes import layout_traits as lt
from narutojax.scenes import traits as tr
from narutojax.scenes.layout_space import layout_frame, layout_of, sample_free_points
from narutojax.scenes.procedural import make_procedural, traited_layout
from tests.test_scene_traits import first_hit


def face_areas_and_normals(scene):
    tri = scene.triangles().astype(np.float64)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(cross, axis=1)
    return 0.5 * norm, cross / norm[:, None], tri.mean(axis=1)


def test_random_winding_flips_about_half_the_faces_and_keeps_every_triangle():
    plain, wound = make_procedural("room", 0), make_procedural("room", 0, ("random_winding",))
    np.testing.assert_array_equal(plain.vertices, wound.vertices)
    np.testing.assert_array_equal(np.sort(plain.faces, axis=1), np.sort(wound.faces, axis=1))
    flipped = np.any(plain.faces != wound.faces, axis=1)
    assert 0.45 < flipped.mean() < 0.55
    _, n_plain, _ = face_areas_and_normals(plain)
    _, n_wound, _ = face_areas_and_normals(wound)
    np.testing.assert_allclose(n_wound[flipped], -n_plain[flipped], atol=1e-5)
    assert layout_of(wound) is not None  # the layout still describes the mesh


@pytest.mark.slow
def test_yaw_turns_the_mesh_about_the_vertical_by_a_non_right_angle():
    plain, turned = make_procedural("office", 1), scenes.load("procedural:office:1:yaw")
    frame = layout_frame(turned)
    angle = np.degrees(np.arctan2(frame[1, 0], frame[0, 0]))
    assert 15.0 - 1e-6 <= abs(angle) <= 75.0 + 1e-6
    np.testing.assert_allclose(frame[2], [0.0, 0.0, 1.0, 0.0], atol=1e-12)  # heights are kept
    np.testing.assert_allclose(tr.transform_exact(plain.vertices, frame), turned.vertices, atol=1e-5)
    assert layout_of(turned) is None
    lo, hi = np.asarray(turned.bound).T
    assert np.all(turned.vertices.min(axis=0) >= lo) and np.all(turned.vertices.max(axis=0) <= hi)


@pytest.mark.parametrize("preset", ["room", "apartment"])
@pytest.mark.slow
def test_wall_heavy_cabinets_stand_against_walls_clear_of_doors_and_furniture(preset):
    base, heavy = traited_layout(preset, 0), traited_layout(preset, 0, ("wall_heavy",))
    added = np.arange(len(base.box_kind), len(heavy.box_kind))
    units_lo, units_hi = heavy.box_lo[len(heavy.box_lo) - len(added) :], heavy.box_hi[len(heavy.box_hi) - len(added) :]
    assert len(added) >= 4 and all(k == "cabinet" for k in heavy.box_kind[-len(added) :])
    rooms = np.asarray(heavy.rooms)
    for lo, hi in zip(units_lo, units_hi):
        assert lo[2] == 0.0 and lt.UNIT_HEIGHT[0] - 1e-9 <= hi[2] <= lt.UNIT_HEIGHT[1] + 1e-9
        against = [np.isclose(lo[:2], r[0, :2]).any() or np.isclose(hi[:2], r[1, :2]).any() for r in rooms
                   if np.all(lo[:2] >= r[0, :2] - 1e-6) and np.all(hi[:2] <= r[1, :2] + 1e-6)]
        assert against == [True], f"cabinet {lo} {hi} is not inside one room against one of its walls"
    zone_lo, zone_hi = lt._door_zones(heavy)
    assert not any(lt._overlaps(lo, hi, zone_lo, zone_hi, 0.0) for lo, hi in zip(units_lo, units_hi))
    furniture = ~np.isin(np.array(heavy.box_kind[: -len(added)]), lt.SHELL_KINDS + ("painting",))
    others_lo, others_hi = heavy.box_lo[: -len(added)][furniture], heavy.box_hi[: -len(added)][furniture]
    assert not any(lt._overlaps(lo, hi, others_lo, others_hi, 0.0) for lo, hi in zip(units_lo, units_hi))
    # the walls (and what stands parallel to them) out-area the floor, and the scene still has free space
    area, normal, _ = face_areas_and_normals(make_procedural(preset, 0, ("wall_heavy",)))
    assert area[np.abs(normal[:, 2]) < 0.1].sum() > area[np.abs(normal[:, 2]) > 0.9].sum()
    assert len(sample_free_points(heavy, 10, seed=0)) == 10


def test_sealed_space_is_surface_no_ray_from_free_space_reaches_and_no_start_falls_in():
    base, sealed = traited_layout("room", 0), traited_layout("room", 0, ("sealed_space",))
    partition = [i for i in range(len(sealed.box_kind)) if sealed.box_kind[i] == "wall" and not any(
        np.array_equal(sealed.box_lo[i], lo) and np.array_equal(sealed.box_hi[i], hi) for lo, hi in zip(base.box_lo, base.box_hi))]
    assert len(partition) == 1
    lo, hi = sealed.box_lo[partition[0]], sealed.box_hi[partition[0]]
    thin = int(np.argmin(hi - lo))
    assert hi[thin] - lo[thin] == pytest.approx(lt.PARTITION)
    room = np.asarray(sealed.rooms)[0]
    # the strip between the partition and the wall it faces
    strip_lo, strip_hi = room[0].copy(), room[1].copy()
    if abs(lo[thin] - room[0, thin]) < abs(room[1, thin] - hi[thin]):
        strip_hi[thin] = lo[thin]
    else:
        strip_lo[thin] = hi[thin]
    depth = strip_hi[thin] - strip_lo[thin]
    assert lt.SEALED_DEPTH[0] - 1e-9 <= depth <= lt.SEALED_DEPTH[1] + 1e-9
    scene = make_procedural("room", 0, ("sealed_space",))
    _, _, centres = face_areas_and_normals(scene)
    within = np.all((centres > strip_lo - 1e-3) & (centres < strip_hi + 1e-3), axis=1)
    inside = within & (centres[:, thin] > strip_lo[thin] + 1e-3) & (centres[:, thin] < strip_hi[thin] - 1e-3)
    assert inside.sum() > 0  # its floor and ceiling strips (and its ends) are ground-truth surface
    points = sample_free_points(sealed, 40, seed=3)
    assert not np.any(np.all((points > strip_lo) & (points < strip_hi), axis=1))
    target = (strip_lo + strip_hi) / 2
    dirs = target[None] - points
    hits = first_hit(scene, points, dirs / np.linalg.norm(dirs, axis=1, keepdims=True))
    assert np.all(hits < np.linalg.norm(dirs, axis=1) - depth / 2 + 1e-3)
