"""Trajectory error of estimated poses against the true ones: ATE and RPE (Sturm et al. 2012, as in evo).

- ATE RMSE: sqrt(mean |t_est - t_gt|^2) over the camera centres. The first pose of a run is known, so
  the raw value needs no alignment; the value after the least-squares SE(3) alignment of the estimated
  centres onto the true ones (Horn / Umeyama without scale) is reported beside it (what SLAM papers
  print, e.g. Co-SLAM's evaluation).
- RPE over consecutive poses (delta 1): E_i = inv(inv(gt_i) gt_{i+1}) inv(est_i) est_{i+1};
  RMSE of its translation (cm) and mean of its rotation angle (deg).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def align_se3(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares rotation R and translation t with gt ~ R est + t. est, gt: (N, 3) -> ((3, 3), (3,))."""
    est, gt = np.asarray(est, np.float64), np.asarray(gt, np.float64)
    mu_e, mu_g = est.mean(axis=0), gt.mean(axis=0)
    cov = (gt - mu_g).T @ (est - mu_e) / max(len(est), 1)
    u, _, vt = np.linalg.svd(cov)
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ d @ vt
    return rot, mu_g - rot @ mu_e


def ate_rmse(est_poses: np.ndarray, gt_poses: np.ndarray, align: bool = False) -> float:
    """ATE RMSE in metres of the centres of (T, 4, 4) pose arrays (align: after ``align_se3``)."""
    est = np.asarray(est_poses, np.float64)[:, :3, 3]
    gt = np.asarray(gt_poses, np.float64)[:, :3, 3]
    if align and len(est) >= 3:
        rot, t = align_se3(est, gt)
        est = est @ rot.T + t
    return float(np.sqrt(np.mean(np.sum((est - gt) ** 2, axis=1))))


def _inverse(pose: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = pose[:3, :3].T
    out[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return out


def relative_pose_error(est_poses: np.ndarray, gt_poses: np.ndarray) -> tuple[float, float]:
    """RPE over consecutive poses of (T, 4, 4) arrays -> (translation RMSE (m), mean rotation (deg))."""
    est, gt = np.asarray(est_poses, np.float64), np.asarray(gt_poses, np.float64)
    if len(est) < 2:
        return 0.0, 0.0
    trans, angles = [], []
    for i in range(len(est) - 1):
        err = _inverse(_inverse(gt[i]) @ gt[i + 1]) @ (_inverse(est[i]) @ est[i + 1])
        trans.append(np.sum(err[:3, 3] ** 2))
        angles.append(np.degrees(Rotation.from_matrix(err[:3, :3]).magnitude()))  # not arccos of the trace: imprecise near 0
    return float(np.sqrt(np.mean(trans))), float(np.mean(angles))


def trajectory_metrics(est_poses: np.ndarray, gt_poses: np.ndarray) -> dict:
    """metrics.json's pose-error keys: ate_rmse_cm (no alignment, the first pose is known),
    ate_rmse_aligned_cm (SE(3)-aligned), rpe_trans_cm, rpe_rot_deg, final_drift_cm."""
    rpe_t, rpe_r = relative_pose_error(est_poses, gt_poses)
    last = np.asarray(est_poses, np.float64)[-1, :3, 3] - np.asarray(gt_poses, np.float64)[-1, :3, 3]
    return {
        "ate_rmse_cm": 100.0 * ate_rmse(est_poses, gt_poses),
        "ate_rmse_aligned_cm": 100.0 * ate_rmse(est_poses, gt_poses, align=True),
        "rpe_trans_cm": 100.0 * rpe_t,
        "rpe_rot_deg": rpe_r,
        "final_drift_cm": 100.0 * float(np.linalg.norm(last)),
    }
