"""metrics.json's ATE and RPE against the field's tool, evo (Grupp 2017), on the same TUM files
(integration tier: evo is that tier's dependency, the ``evo`` extra)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from narutojax import trajectories
from narutojax.eval.trajectory_error import trajectory_metrics

pytestmark = pytest.mark.integration


def _walk(rng, n: int, step_m: float, step_deg: float, start=None) -> np.ndarray:
    """n camera-to-world poses, each a random move of about step_m and step_deg from the last."""
    poses = [np.eye(4) if start is None else start]
    for _ in range(n - 1):
        move = np.eye(4)
        move[:3, :3] = Rotation.from_rotvec(rng.normal(0, np.radians(step_deg), 3)).as_matrix()
        move[:3, 3] = rng.normal(0, step_m, 3)
        poses.append(poses[-1] @ move)
    return np.stack(poses)


def test_ate_and_rpe_match_evo_on_the_same_files(tmp_path):
    from evo.core import metrics as evo_metrics
    from evo.core.units import Unit
    from evo.tools import file_interface

    rng = np.random.default_rng(0)
    gt = _walk(rng, 120, 0.08, 4.0)
    # the estimate: the truth with a slow drift and per-pose noise (the first pose known)
    drift = _walk(rng, 120, 0.004, 0.3)
    est = np.einsum("nij,njk->nik", gt, drift)
    trajectories.write_tum(tmp_path / "gt.txt", gt)
    trajectories.write_tum(tmp_path / "est.txt", est)
    ours = trajectory_metrics(trajectories.read_poses(tmp_path / "est.txt"), trajectories.read_poses(tmp_path / "gt.txt"))

    ref, estimate = file_interface.read_tum_trajectory_file(str(tmp_path / "gt.txt")), file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt"))
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, estimate))
    aligned = file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt"))
    aligned.align(ref, correct_scale=False)
    ape_aligned = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape_aligned.process_data((ref, aligned))
    rpe_t = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1, delta_unit=Unit.frames, all_pairs=False)
    rpe_t.process_data((ref, estimate))
    rpe_r = evo_metrics.RPE(evo_metrics.PoseRelation.rotation_angle_deg, delta=1, delta_unit=Unit.frames, all_pairs=False)
    rpe_r.process_data((ref, estimate))
    rmse, mean = evo_metrics.StatisticsType.rmse, evo_metrics.StatisticsType.mean

    assert ours["ate_rmse_cm"] > 1.0  # a real error, not a trivial match
    assert ours["ate_rmse_cm"] == pytest.approx(100 * ape.get_statistic(rmse), rel=1e-6)
    assert ours["ate_rmse_aligned_cm"] == pytest.approx(100 * ape_aligned.get_statistic(rmse), rel=1e-5)
    assert ours["rpe_trans_cm"] == pytest.approx(100 * rpe_t.get_statistic(rmse), rel=1e-6)
    assert ours["rpe_rot_deg"] == pytest.approx(rpe_r.get_statistic(mean), rel=1e-5)
