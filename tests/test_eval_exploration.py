"""Exploration figures of a run (eval.exploration) on hand-made actions and an open-sided room."""

import numpy as np
import trimesh

from narutojax import geometry, scenes
from narutojax.config import CameraConfig
from narutojax.eval.exploration import empty_share, exploration_stats, observe_stops, revisited_share
from narutojax.planning.protocol import MOVE, OBSERVE, STAY
from narutojax.sim import Sensor


def test_stops_and_revisits_by_hand():
    actions = np.array([MOVE, OBSERVE, OBSERVE, MOVE, MOVE, OBSERVE, STAY, OBSERVE, OBSERVE])
    xs = np.array([0.0, 0.1, 0.1, 0.1, 0.2, 0.3, 0.3, 0.3, 0.3, 0.3])  # poses: the first, then one per step
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, 0, 3] = xs
    stops = observe_stops(actions, poses)
    # Observe runs start at steps 1, 5 and 7; each turns from the pose before it: poses 1, 5 and 7
    assert stops[:, 0].tolist() == [0.1, 0.3, 0.3]
    assert revisited_share(stops, 0.5) == 2 / 3  # both later stops lie within 0.5 m of the first
    assert revisited_share(stops, 0.15) == 1 / 3  # only the third: 0 m from the second
    assert revisited_share(np.zeros((0, 3))) == 0.0


def test_empty_frames_in_a_room_with_an_open_side(tmp_path):
    room = trimesh.creation.box((4.0, 3.0, 2.5)).subdivide().subdivide()
    room.invert()
    room.update_faces(~(room.triangles_center[:, 0] > 1.99))  # the +x side open
    room.export(tmp_path / "open.ply")
    sensor = Sensor(scenes.load(str(tmp_path / "open.ply")), CameraConfig(downsample=8))
    eye = np.array([1.5, 0.0, 0.0])  # 0.5 m from the opening: it fills the view
    out = np.asarray(geometry.look_at(eye, eye + [1.0, 0.0, 0.0]))  # through the opening
    wall = np.asarray(geometry.look_at(eye, eye - [1.0, 0.0, 0.0]))  # at the closed -x wall
    assert empty_share(sensor, out) > 0.9 and empty_share(sensor, wall) == 0.0
    actions = np.array([OBSERVE, OBSERVE, OBSERVE, MOVE])
    poses = np.stack([wall, out, wall, out, wall])  # Observe steps produce poses 1..3: out, wall, out
    stats = exploration_stats(sensor, actions, poses)
    assert stats["observe_share"] == 0.75 and stats["stops"] == 1 and stats["stops_revisited_share"] == 0.0
    assert stats["observe_empty_frame_share"] == 2 / 3
