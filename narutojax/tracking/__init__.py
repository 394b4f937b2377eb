"""Camera tracking (the Neural SLAM rows, SPEC section 6): estimating each frame's pose.

Modules:
- ``tracker``: ``make_tracker(tracking_cfg, camera, field, far, noise=None) -> Tracker`` (Co-SLAM's tracker with
  the map frozen, Adam or Gauss-Newton; the ICP front end below; ``motion_prior``);
- ``odometry``: frame-to-frame projective point-to-plane ICP on a regular depth grid (ours);
- ``keyframe_bank``: the odometry's fixed-capacity bank of keyframes and frame-to-keyframe refinement.
"""
