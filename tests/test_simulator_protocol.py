"""The simulator protocol (``sim.simulator``): a simulator with only ``bound``, ``camera``, ``observe``
and ``move_free`` runs a whole run; the host reaches the optional parts (``frames``, ``ground_truth``,
``close``) only where a simulator has them."""

import json

import numpy as np
import pytest

import narutojax
from narutojax import config as C
from narutojax import scenes
from narutojax.ground_truth import start_pose
from narutojax.run_parts import RunParts, frame_source
from narutojax.sim.frames import ObservedFrames, SensorFrames
from narutojax.sim.simulator import HostSimulator, Simulator, scene_simulator


class ProtocolOnly:
    """A simulator with the protocol's four members only, observing through another one."""

    def __init__(self, inner: Simulator):
        self._inner = inner
        self.bound, self.camera = inner.bound, inner.camera

    def observe(self, pose, pixel_index, key):
        return self._inner.observe(pose, pixel_index, key)

    def move_free(self, p0, p1):
        return self._inner.move_free(p0, p1)


@pytest.fixture(scope="module")
def debug_simulator():
    config = C.assemble(None, "debug", [])
    sim = scene_simulator(config, scenes.load(config.scene.spec, config.scene))
    yield config, sim
    sim.close()


def test_scene_simulator_carries_the_configs_sensor_settings(debug_simulator):
    config, sim = debug_simulator
    assert isinstance(sim, HostSimulator) and isinstance(sim, Simulator)
    assert sim.camera == config.camera and sim.agent_radius == config.planning.agent_radius
    assert sim.depth_noise == C.depth_noise(config) and sim.max_escape == config.loop.egress_max_escape
    np.testing.assert_allclose(sim.bound, sim.ground_truth.scene.bound)


def test_a_protocol_only_simulator_gets_frames_through_its_observe(debug_simulator):
    config, sim = debug_simulator
    bare = ProtocolOnly(sim)
    assert isinstance(frame_source(sim), SensorFrames) and isinstance(frame_source(bare), ObservedFrames)
    pose = np.asarray(start_pose(sim.ground_truth, 0, config.loop, config.planning.agent_radius))
    pixels = np.arange(0, config.camera.width // config.camera.downsample * 4, 3)
    # the debug preset has no depth noise, so the two sources agree to the bit
    for a, b in zip(frame_source(sim).pixels(5, pose, pixels, noise_seed=5, miss_depth=sim.miss_depth), frame_source(bare).pixels(5, pose, pixels, noise_seed=5)):
        np.testing.assert_array_equal(a, b)
    assert np.any(frame_source(bare).pixels(5, pose, pixels)[1] > 0)


@pytest.mark.integration  # two whole runs
def test_a_protocol_only_simulator_runs_as_the_mujoco_one_without_gt_audits(tmp_path, debug_simulator):
    config, sim = debug_simulator
    config = C.assemble(None, "debug", ["loop.eval_points=5000"], steps=12, chunk=6)
    scene = sim.ground_truth.scene
    start = start_pose(sim.ground_truth, 0, config.loop, config.planning.agent_radius)
    runs = {}
    for name, simulator in (("mujoco", sim), ("bare", ProtocolOnly(sim))):
        runs[name] = narutojax.run(config, tmp_path / name, progress=False, parts=RunParts(simulator=simulator, first_pose=start, scene=scene))
    np.testing.assert_array_equal(runs["mujoco"].poses, runs["bare"].poses)
    full, bare = (json.loads((tmp_path / name / "metrics.json").read_text()) for name in ("mujoco", "bare"))
    assert full["completion_ratio"] == bare["completion_ratio"]  # the observed-only mesh marked the same frames
    assert full["gt_collisions"] == 0 and "gt_collisions" not in bare and bare["gt_checks"].startswith("absent")


def test_a_protocol_only_simulator_without_a_start_is_refused_by_name(debug_simulator):
    config, sim = debug_simulator
    with pytest.raises(ValueError, match="ProtocolOnly has no ground_truth oracle.*first_pose"):
        narutojax.run(C.assemble(None, "debug", [], steps=2), None, progress=False, parts=RunParts(simulator=ProtocolOnly(sim), scene=sim.ground_truth.scene))
