"""The done rule (narutojax.stop_rule) against hand-made histories, and the host-side progress of a
run's frames against marking the used frames directly; mesh files stop by default, built-in scenes not."""

import dataclasses

import numpy as np
import pytest

from narutojax import geometry
from narutojax.config import CameraConfig, assemble
from narutojax.eval import observed as obs
from narutojax.mapping.frame import MISS_DEPTH
from narutojax.passive import SensorFrames
from narutojax.planning.box_scenes import box_room
from narutojax.scenes.base import make_scene
from narutojax.sim import Sensor
from narutojax.stop_rule import SurfaceProgress, frame_used, surface_stalled


def test_stalled_only_when_the_window_is_spanned_and_growth_is_below_the_share():
    steps, counts = [0, 50, 100, 150], [100, 180, 195, 196]
    assert not surface_stalled(steps[:2], counts[:2], window=100, min_growth=0.05)  # history spans 50 < 100 steps
    assert not surface_stalled(steps[:3], counts[:3], window=100, min_growth=0.05)  # 195 - 100 = 95 >= 9.75
    assert surface_stalled(steps, counts, window=100, min_growth=0.1)  # 196 - 180 = 16 < 19.6
    assert not surface_stalled(steps, counts, window=100, min_growth=0.05)  # 16 >= 9.8
    assert surface_stalled(steps, counts, window=50, min_growth=0.01)  # 196 - 195 = 1 < 1.96
    assert not surface_stalled([0, 200], [0, 0], window=100, min_growth=0.5)  # nothing observed: not done
    # the reference is the last count at or before steps[-1] - window (here step 50 for 160 - 100 = 60)
    assert surface_stalled([0, 50, 70, 160], [10, 100, 150, 105], window=100, min_growth=0.1)


def test_stalled_by_count_gains_fewer_than_the_cells_whatever_the_size():
    small, large = [100, 180, 195, 196], [8000, 8500, 8590, 8595]  # both gained 16 resp. 95 cells over the last 100 steps
    steps = [0, 50, 100, 150]
    assert surface_stalled(steps, small, window=100, min_cells=20) and not surface_stalled(steps, small, window=100, min_cells=10)
    assert not surface_stalled(steps, large, window=100, min_cells=20)  # 95 new cells: a room's worth, not done
    assert surface_stalled(steps, large, window=100, min_growth=0.05)  # ... though only 1.1 % of the count: the share rule stops
    assert not surface_stalled(steps, large, window=100)  # both tests off


def test_frames_used_are_the_keyframe_and_map_update_steps():
    steps = np.arange(1, 13)
    assert np.array_equal(np.flatnonzero(frame_used(steps, 4, 6)) + 1, [4, 6, 8, 12])


@pytest.fixture(scope="module")
def room():
    vertices, faces, bound = box_room(size=(4.0, 3.0, 2.5), furniture=[((2.5, 1.0, 0.0), (3.5, 2.0, 1.0))])
    sensor = Sensor(make_scene(vertices, faces, "room", bound=bound), CameraConfig(downsample=10))
    yield sensor, bound
    sensor.close()


def test_progress_marks_each_used_frame_at_the_true_pose_before_its_move(room):
    sensor, bound = room
    config = assemble(None, "debug")
    config = dataclasses.replace(config, camera=CameraConfig(downsample=10), mapping=dataclasses.replace(config.mapping, keyframe_every=2, map_every=2), loop=dataclasses.replace(config.loop, done_window=2, done_growth=0.5))
    views = [geometry.look_at([1.0, 1.5, 1.2], [3.0, y, 1.0]) for y in (1.5, 0.5, 2.5, -1.0, 1.5)]
    true = np.stack(views).astype(np.float64)  # gt_pose after steps 1..5
    records = {"gt_pose": true, "tracked_pose": np.concatenate([true[:1], true[:-1]])}
    first = true[0]
    progress = SurfaceProgress(SensorFrames(sensor), config, bound, first, MISS_DEPTH)
    done = progress.add(records, 1)
    expected = obs.SurfaceMarks(bound, config.mapping.truncation)
    source = SensorFrames(sensor)
    expected.mark(source, config.camera, first[None], miss_depth=MISS_DEPTH)
    for step in (2, 4):  # used steps; step s observes at the true pose after step s - 1
        expected.mark(source, config.camera, true[step - 2][None], first_frame=step, miss_depth=MISS_DEPTH)
    assert np.array_equal(progress.marks.mask, expected.mask)
    assert progress.curve() == {"steps": [0, 5], "cells": [progress.counts[0], expected.count]}
    assert done == (expected.count - progress.counts[0] < 0.5 * expected.count)
    # a chunk that sees nothing new: the count stays, so the run is done (growth 0 < 50 %)
    assert progress.add({"gt_pose": true[:2], "tracked_pose": true[:2]}, 6) and progress.stalled_at == (5 if done else 7) and progress.growth() < 0.5



def test_the_mesh_space_adds_every_other_steps_frame_and_leaves_the_rules_marks(room):
    sensor, bound = room
    config = assemble(None, "debug")
    config = dataclasses.replace(config, camera=CameraConfig(downsample=10), mapping=dataclasses.replace(config.mapping, keyframe_every=2, map_every=2))
    views = [geometry.look_at([1.0, 1.5, 1.2], [3.0, y, 1.0]) for y in (1.5, -1.0, 2.5, 0.5)]
    true = np.stack(views).astype(np.float64)  # gt_pose after steps 1..4
    records = {"gt_pose": true, "tracked_pose": np.concatenate([true[:1], true[:-1]])}
    progress = SurfaceProgress(SensorFrames(sensor), config, bound, true[0], MISS_DEPTH)
    progress.add(records, 1)
    rule_mask = progress.marks.mask.copy()
    space = progress.every_frame_space(records)
    assert np.array_equal(progress.marks.mask, rule_mask)  # the rule's marks are unchanged
    every = obs.SurfaceMarks(bound, config.mapping.truncation)
    before = np.concatenate([true[:1], true[:-1]])  # step s casts at the true pose after step s - 1
    every.mark(SensorFrames(sensor), config.camera, true[:1], miss_depth=MISS_DEPTH)  # the start frame
    for step in range(1, 5):
        every.mark(SensorFrames(sensor), config.camera, before[step - 1][None], first_frame=step, miss_depth=MISS_DEPTH)
    assert np.array_equal(space.mask, every.space().mask)
    assert space.mask.sum() > progress.marks.space().mask.sum()  # step 3 looked away from steps 2 and 4 and adds space

def test_a_mesh_file_stops_when_done_by_default_and_built_in_scenes_keep_their_budget():
    assert assemble("/data/scan.ply").loop.stop_when_done
    assert assemble("/data/scan.ply", "replica").loop.stop_when_done
    assert not assemble("/data/scan.ply", overrides=["loop.stop_when_done=false"]).loop.stop_when_done
    for spec in ("procedural:room", "replica:office0", "mp3d:abc", None):
        assert not assemble(spec, "debug" if spec is None else None).loop.stop_when_done


@pytest.mark.integration
def test_a_scan_stops_once_its_observed_surface_stops_growing(tmp_path):
    import json

    import trimesh

    from narutojax import runner

    vertices, faces, _ = box_room(size=(4.0, 3.0, 2.5), furniture=[((1.0, 1.0, 0.0), (1.6, 1.8, 0.8))])
    trimesh.Trimesh(vertices, faces, process=False).export(tmp_path / "scan.ply")
    # a coarse rule so that this small run meets it: 20 steps of less than 50 % growth
    cfg = assemble(str(tmp_path / "scan.ply"), "debug", ["loop.done_window=20", "loop.done_growth=0.5", "loop.chunk=10"], steps=80)
    assert cfg.loop.stop_when_done  # a mesh file: by default
    result = runner.run(cfg, tmp_path / "run", progress=False)
    stopped = result.metrics["stopped_early"]
    assert stopped["rule"] == "surface" and (stopped["growth"] < 0.5 or stopped["new_cells"] < 10) and stopped["window"] == 20
    assert result.metrics["steps"] == stopped["step"] == result.metrics["done_at_step"] < 80
    curve = result.metrics["observed_surface_curve"]
    assert curve["steps"][-1] == stopped["step"] and curve["cells"][-1] > 0
    assert json.loads((tmp_path / "run" / "metrics.json").read_text())["stopped_early"]["rule"] == "surface"
