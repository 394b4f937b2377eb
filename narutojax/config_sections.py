"""The config sections: frozen dataclasses, one field one comment (``docs_gen`` turns the comments into
docs/CONFIG.md). ``narutojax.config`` re-exports them and builds the whole Config, presets and
overrides on top; import them from there.

Every value defaults to SPEC (``../shared/SPEC.md``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

TRACED_PLACEHOLDER = "<traced>"  # what ``config.untraced`` puts in place of a traced value (a cache key, never a setting)


@dataclass(frozen=True)
class CameraConfig:
    width: int = 1200  # full-resolution image width in pixels (Replica camera)
    height: int = 680  # full-resolution image height in pixels
    fx: float = 600.0  # focal length along x in pixels, at full resolution
    fy: float = 600.0  # focal length along y in pixels, at full resolution
    cx: float = 599.5  # principal point x in pixels, at full resolution
    cy: float = 339.5  # principal point y in pixels, at full resolution
    downsample: int = 1  # integer factor dividing width, height and intrinsics (CPU runs)
    far: float = 5.0  # far plane of ray sampling in metres
    max_depth: float = 10.0  # the sensor reads nothing beyond this range (depth 0)
    min_depth: float = 0.0  # returns closer than this are invalid (depth 0, no evidence; a real sensor's dead zone)
    depth_noise_std: float = 0.0  # deprecated alias of noise.depth_std (an error if both are set)
    shading: bool = False  # multiply colour by a simple headlight Lambert term
    depth_scale: float = 0.0  # depth PNG units per metre of a recorded sequence (narutojax map --sequence); 0: the folder's intrinsics file, else the layout's (TUM 5000, Replica 6553.5)

    @property
    def image_width(self) -> int:
        """Width after downsampling."""
        return self.width // self.downsample

    @property
    def image_height(self) -> int:
        """Height after downsampling."""
        return self.height // self.downsample

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) after downsampling (pixel centres keep their meaning)."""
        s = float(self.downsample)
        return (self.fx / s, self.fy / s, (self.cx + 0.5) / s - 0.5, (self.cy + 0.5) / s - 0.5)


@dataclass(frozen=True)
class SceneConfig:
    spec: str = "procedural:office"  # procedural:<preset>[:<seed>[:<trait>,...]], replica:<scene>, mp3d:<scene> or a mesh path
    data_root: str = ""  # dataset root; empty: $NARUTOJAX_DATA, else ./data
    unit_scale: float = 1.0  # multiply loaded vertex coordinates by this (e.g. 0.001 for mm)
    up_axis: str = "z"  # up axis of the input mesh: x, y or z (rotated to z up), or auto (gravity from the mesh: the floor that furniture stands on, face winding not trusted; narutojax.scenes.gravity)
    align_walls: bool = True  # with up_axis=auto: then turn about the vertical so the dominant walls line up with x and y (the axis-aligned bound fits the room); false: gravity only
    rotation: tuple = ()  # applied after up_axis: 3 Euler angles in degrees (extrinsic x, then y, then z) or a 3x3 matrix; empty: none
    bound_margin: float = 0.1  # margin in metres added to a mesh box when no preset bound exists
    bound: tuple = ()  # explicit ((xmin,xmax),(ymin,ymax),(zmin,zmax)); empty: preset or mesh box


@dataclass(frozen=True)
class MappingConfig:
    n_levels: int = 16  # hash grid levels
    features_per_level: int = 2  # features stored per level entry
    log2_table_size: int = 16  # log2 of entries per hashed level
    base_resolution: int = 16  # coarsest grid resolution
    finest_voxel: float = 0.02  # finest resolution = int(max_extent / finest_voxel)
    hash_init_scale: float = 1e-4  # grid parameters start uniform in +- this
    encoding_backend: str = "auto"  # hash encoding kernel: auto (native C++ on the CPU where built, else XLA), native (C++ FFI, CPU only) or xla (pure JAX, the reference)
    oneblob_bins: int = 16  # OneBlob bins per coordinate
    geo_hidden: int = 32  # hidden width of the geometry MLP
    geo_feat_dim: int = 15  # geometry features passed to the colour MLP (besides the SDF)
    color_hidden: int = 32  # hidden width of the colour MLP
    truncation: float = 0.1  # SDF truncation in metres; network SDF is in these units
    n_stratified: int = 32  # stratified samples per ray in [0, far]
    n_importance: int = 11  # samples per ray in [D - tr, D + tr] (or extra stratified if no depth)
    jitter_band: bool = True  # the n_importance samples jittered in their bins (spec: "jittered"); false: evenly spaced from D - tr to D + tr, ends included (no depth: from 0 to far), as Co-SLAM
    sharpness: float = 10.0  # w = sigmoid(k s) sigmoid(-k s) with k this value
    w_rgb: float = 5.0  # colour loss weight
    w_rgb_no_depth: float = 0.05  # colour loss weight on rays without valid depth
    w_depth: float = 0.1  # depth loss weight
    w_sdf: float = 1000.0  # SDF (band) loss weight
    w_free: float = 10.0  # free-space loss weight
    miss_free_space: bool = True  # a ray with no return within max_depth is free space up to min(far, the bound) (ours); False: no evidence (paper)
    w_smooth: float = 1e-6  # feature smoothness loss weight
    w_uncertainty: float = 0.005  # Kendall uncertainty loss weight
    kendall_geometry: bool = True  # Eq. 8 trains the geometry too (through d_hat and the weights in sigma_hat^2); False: only sigma^2
    smooth_lattice: int = 32  # points per side of the random smoothness lattice
    smooth_spacing: float = 0.1  # lattice spacing in metres
    smooth_margin: float = 0.05  # the smoothness lattice keeps this far inside the bound (metres)
    lr: float = 0.01  # Adam learning rate (grid and decoders)
    beta1: float = 0.9  # Adam beta1
    beta2: float = 0.99  # Adam beta2
    eps: float = 1e-15  # Adam epsilon
    decoder_weight_decay: float = 1e-6  # weight decay on the decoders
    decoder_eps: float = 1e-8  # Adam epsilon of the decoders (Co-SLAM: torch default; 1e-15 is the grid's)
    first_frame_iters: int = 200  # iterations on the first frame
    keyframe_every: int = 5  # a keyframe every this many steps
    keyframe_pixel_ratio: float = 0.05  # share of a keyframe's pixels stored
    map_every: int = 5  # a map update every this many steps
    map_iters: int = 10  # iterations per map update
    bundle_adjust: bool = False  # map updates also refine the keyframe poses and the current frame's (Co-SLAM's global bundle adjustment; the first keyframe stays fixed); for tracked scans (narutojax map --tracking)
    ba_lr_rot: float = 1e-3  # bundle_adjust: Adam learning rate of the pose rotations (axis-angle, radians; Co-SLAM mapping lr_rot)
    ba_lr_trans: float = 1e-3  # bundle_adjust: Adam learning rate of the pose translations (metres; Co-SLAM mapping lr_trans)
    n_rays: int = 2048  # rays per iteration from the keyframe database
    min_current_rays: int = 100  # at least this many current-frame rays per iteration
    keyframe_capacity: int = 0  # keyframes kept; 0: steps // keyframe_every + 1
    uncertainty: str = "grid"  # uncertainty representation: grid (paper) or net (ablation)
    uncertainty_voxel: float = 0.1  # uncertainty grid voxel size in metres
    uncertainty_init: float = 3.0  # raw initial uncertainty (sigma^2 = softplus(u) + min)
    uncertainty_min: float = 0.01  # floor added to softplus(u)
    uncertainty_lr: float = 0.3  # Adam learning rate of the uncertainty grid (tuned on a noisy/clean plane)
    uncertainty_every: int = 5  # the uncertainty optimiser steps every this many iterations
    uncertainty_eps: float = 1e-7  # Adam epsilon of the uncertainty optimiser (damps voxels seen only through tiny weights)
    uncertainty_net_lr: float = 0.01  # Adam learning rate of the Uncertainty Net ablation
    active_rays: bool = True  # active ray sampling (paper section 3.4)
    active_oversample: int = 4  # candidate rays drawn per kept ray
    n_active: int = 500  # most uncertain rays kept
    mesh_voxel: float = 0.02  # marching-cubes lattice spacing in metres (final mesh)
    mesh_sdf_clip: float = 3.0  # cells with |s| >= this (truncation units) are left empty


@dataclass(frozen=True)
class PlanningConfig:
    voxel: float = 0.1  # SDF / uncertainty volume voxel size in metres
    surface_band: float = 0.05  # uncertainty counts where 0 <= SDF < this (metres)
    goal_xy_step: float = 0.2  # goal spacing in x and y (metres)
    goal_z_offsets: tuple = (1.0, 2.0, 3.0)  # goal layers, metres above the bound's floor
    efficient_goal_z_offsets: tuple = (1.0, 1.5, 2.0)  # efficient: its goal layers (metres above the bound's floor) in place of goal_z_offsets, with one at about a camera's height (the 2 m layer looked down on the office from 1.9 m: its low furniture sides were seen late); () = goal_z_offsets
    top_k: int = 300  # most uncertain reachable targets
    target_cell: float = 1.0  # efficient: the top_k targets spread out, each cube of this size (metres) on the lattice gives at most targets_per_cell of them (0: the plain top_k; the paper variant always takes the plain top_k)
    targets_per_cell: int = 2  # efficient, with target_cell > 0: the most targets one cube gives
    efficient_top_k: int = 0  # efficient, with target_cell > 0: how many targets it keeps: 0 = top_k; -1 = targets_per_cell for each target_cell cube's worth of the lattice's volume, never fewer than top_k (the open-ceiling apartment: 647; the room: 300); on the apartment, 1000 steps, -1 against 0 was inconclusive (docs/RESULTS.md, session 20)
    spread_targets: str = "all"  # efficient, with target_cell > 0: which targets the cap per cube applies to, all or frontier (unexplored space spreads; surface targets keep the plain top_k ranking)
    min_goal_dist: float = 0.5  # a goal-target pair counts beyond this distance
    max_goal_dist: float = 2.0  # and below this distance
    efficient_max_goal_dist: float = 3.5  # efficient: the goal-target range's upper end in place of max_goal_dist (metres; ours: a goal counts the targets it sees up to 3.5 m, so it is chosen for whole walls and rooms, not for the patch within 2 m; 0: max_goal_dist, the paper's 2 m)
    goal_free_sdf: float = 0.08  # a goal is free when SDF >= this at it and its 6 neighbours
    visibility_samples: int = 30  # SDF samples along a goal-target segment
    n_lookat: int = 10  # look-at points per goal
    rrt_step: float = 0.1  # E-RRT step length
    rrt_extend_steps: int = 10  # fast-tree: steps per extension
    rrt_max_nodes: int = 4096  # node capacity
    rrt_max_iters: int = 2000  # iterations before giving up
    rrt_direct_line: bool = True  # try the straight line to the goal each iteration
    rrt_fast_tree: bool = True  # extend up to rrt_extend_steps per sample
    collision_step: float = 0.02  # segment collision check spacing
    agent_radius: float = 0.05  # agent sphere radius; collision where SDF <= this
    collision_margin: float = 0.03  # map checks need SDF > agent_radius + this: trilinear lookups of a 0.1 m distance volume overestimate clearance near edges and thin legs (seen up to 2 cm)
    max_translation: float = 0.1  # per-step translation limit (metres)
    max_rotation_deg: float = 10.0  # per-step rotation limit (degrees)
    plan_retries: int = 1  # retries before a goal is marked unreachable
    rrt_sample_tries: int = 8  # free-space sampling: uniform candidates per RRT sample, the first free one is used
    max_path_len: int = 1024  # path buffer capacity (nodes); a longer path counts as a failed plan
    reachability: str = "lattice"  # reachability filter: lattice (flood fill of the free voxel lattice) or rrt (full-volume RRT)
    reach_max_nodes: int = 16384  # node capacity of the full-volume RRT behind the reachability mask
    reach_max_iters: int = 8192  # iterations of the full-volume RRT
    reach_radius: float = 0.1  # a voxel farther than this from every full-volume RRT node is unreachable (one step)
    target_ties: str = "nearest"  # equal-sigma^2 targets (never observed) ranked: nearest (toward the agent, ours) or index (the reference's flat order)
    visibility_lookup: str = "nearest"  # SDF lookup along goal-target segments: nearest (the reference) or trilinear
    goal_batch: int = 256  # goals per lax.map batch of the aggregation (bounds memory)
    pair_capacity: float = 0.2  # share of a batch's goal-target pairs whose visibility is tested compactly (more: dense)
    stay_steps: int = 5  # after a failed plan, Stay this many steps before planning again (a map update comes every 5)
    escape: bool = True  # when the map puts the agent in its collision zone, first move to the nearest free lattice point (ours; False: plan anyway, the paper)
    escape_max_dist: float = 1.0  # the escape target lies within this distance (metres); none there: Stay
    variant: str = "paper"  # planner: paper (the paper's targets, with the fidelity fixes) or efficient (ours: observation counts, retiring targets, frontiers, travel cost)
    view_hfov_deg: float = 90.0  # efficient: horizontal field of view of the planner's camera model (the Replica camera)
    view_vfov_deg: float = 59.0  # efficient: vertical field of view of the planner's camera model
    view_range: float = 5.0  # efficient: observation range on the map (the mapper's far)
    lookat_view_share: float = 0.7  # efficient: a look-at point counts as seen once it lies within this share of the half fields of view (within view_range, with a line of sight on the map): the agent turns until it is in view, not until it faces it
    lookat_views: int = 1  # efficient: look-at points are taken among the targets that this many views from the goal see (greedy cover by value; the agent turns to the first on the way; 0: the goal's n_lookat most uncertain targets, the paper)
    lookat_view_gain: float = 0.25  # efficient: a second (third ...) view counts only if it adds at least this share of the first view's value
    turn_goals: int = 0  # efficient: the best this many goals of a search are re-weighted by the steps their visit takes, max(travel, turning to their look-at views) at the motion limits, and by the share of their value those views cover (information per step of turning too; 0: travel only)
    min_goal_travel: float = 1.0  # efficient: a goal at least this far from the agent is preferred whenever one scores (look on the way, not turn in place again: 10 steps of travel give 100 deg of turning; 0: none)
    view_rays: tuple = (48, 28)  # efficient: rays (across, down) cast through the map each step for the observation counts (1.9 deg apart: about one voxel at 3 m, so what a frame sees is counted observed)
    counts_from: str = "map"  # efficient: the observation counts' rays end at the map's first surface (map) or at the depth the simulator measures for the same pixels, cast every step (sensor; the counts' grid is then the camera's own)
    retire_after: int = 30  # efficient: a target observed this many steps without its sigma^2 dropping is retired
    revisit_factor: float = 0.25  # efficient: the score of a goal within 0.5 m of a goal planned before is multiplied by this (a viewpoint used once has given most of what it sees; 1: none)
    pending_steps: int = 10  # efficient: a surface target observed within this many steps is no target yet (the map has not trained on those frames: two map updates); 0: none
    seen_halving: float = 5.0  # efficient: a surface target observed n times is worth sigma^2 / (1 + n / this): coverage first, the map's learning after (0: sigma^2, no discount, as before session 18)
    retire_ratio: float = 0.8  # efficient: "not dropping" = sigma^2 still >= this share of its value at the first observation
    region_size: float = 1.0  # efficient: diminishing returns, a goal's score sums sqrt(region sum) over target regions of this size (metres)
    travel_scale: float = 3.0  # efficient: goal scores are divided by 1 + distance / this (metres)
    travel_metric: str = "geodesic"  # efficient: the distance in the travel cost: geodesic (shortest free lattice path from the agent; a goal the flood fill never reaches scores 0) or euclidean
    egress_open_dirs: int = 3  # efficient: the flood fill leaves out lattice points from which this many of the 4 horizontal axis directions run through observed free space out of the bound (the map's side of the egress guard: above the walls of a scan without a ceiling); 0: none
    remember_refusals: bool = True  # a waypoint the simulator refused (GT geometry or the egress guard) is solid on the planner's map for the rest of the run (ours; False: Stay and replan, which may plan the same move again)
    goals_reachable: bool = True  # a goal counts only where the reachability mask holds at it (ours: the paper filters the targets and lets the E-RRT fail on goals outside the navigable space, then bans them); False: the paper
    path_planner: str = "auto"  # path to the goal: errt (the paper's E-RRT), lattice (shortest free lattice path, shortcut; ours) or auto (errt for variant paper, lattice for efficient)
    no_goal_look_around: bool = True  # when no goal scores, turn in place through n_lookat views around the vertical (ours); False: Stay (paper)
    ban_map_updates: int = 10  # a goal whose plan failed from a free start is banned for this many map updates (0: for good, the paper)


@dataclass(frozen=True)
class LoopConfig:
    steps: int = 2000  # active steps
    seed: int = 0  # PRNG seed (start pose, sampling)
    trials: int = 1  # trials per scene (the paper: 5)
    chunk: int = 50  # steps per lax.scan chunk between host I/O
    checkpoint_every: int = 500  # orbax checkpoint every this many steps (0: only at the end)
    snapshot_every: int = 0  # mesh snapshot (5 cm) every this many steps (0: never)
    ablation: str = ""  # "", no-active-rays or uncertainty-net
    eval_points: int = 200_000  # points sampled per mesh for the metrics
    start: tuple = ()  # start pose (x, y, z) or (x, y, z, yaw_deg) in metres / degrees (yaw about +z from +x; level view); empty: sampled from the seed
    start_clearance: float = 0.3  # a sampled start keeps this far from every face (metres)
    start_hit_ratio: float = 0.9  # a sampled start needs this share of its horizontal panorama's rays (+-30 deg) to hit (open scans: lower it)
    stop_when_done: bool = False  # end the run early, saying so, when no target is left above done_sigma2 (checked after each chunk)
    done_sigma2: float = 0.05  # with stop_when_done: the largest target sigma^2 (planner's targets_left) below which the scene counts as done
    egress_max_escape: float = 0.5  # GT egress guard: a move may not end where more than this share of the horizontal panorama's rays escape, or outside the bound (1: bound only)


@dataclass(frozen=True)
class TrackingConfig:
    enabled: bool = False  # track each frame's pose with the map frozen (Neural SLAM); False: the agent's pose is what it commanded
    iters: int = 10  # optimiser iterations per frame (Co-SLAM Replica: 10)
    optimizer: str = "adam"  # adam (Co-SLAM: lr_rot / lr_trans; 10 steps move at most about 1 cm) or gauss_newton (ours: a damped Gauss-Newton step on the same losses' residuals each iteration; meets the oracle thresholds on a converged map, but on a young map it follows the map's errors: 3.5 cm off a perfect prior at the demo orbit's first tracked frame)
    gn_damping: float = 0.01  # gauss_newton: Levenberg-Marquardt damping, a share of the normal matrix's diagonal added to it
    gn_degenerate: float = 0.0  # gauss_newton: no step along the normal matrix's eigen-directions whose eigenvalue is below this share of the largest (ours: degeneracy-aware steps; a view of a plane fixes 3 of the 6 directions); 0: every direction, the damped step
    gn_max_step: float = 0.05  # gauss_newton: an iteration's step is scaled down to at most this (radians of rotation, metres of translation)
    n_pixels: int = 1024  # pixels rendered per iteration (Co-SLAM: 1024)
    pool_pixels: int = 2048  # pixels cast per tracked frame (each with its depth-edge stencil); every iteration draws n_pixels of the usable ones
    lr_rot: float = 1e-3  # optimizer=adam: learning rate of the rotation update (axis-angle, radians; Co-SLAM Replica 1e-3)
    lr_trans: float = 1e-3  # optimizer=adam: learning rate of the translation update (metres; Co-SLAM Replica 1e-3)
    w_rgb: float = 5.0  # colour loss weight (Co-SLAM tracks with its training weights)
    w_depth: float = 0.1  # depth loss weight
    w_sdf: float = 1000.0  # SDF (band) loss weight
    w_free: float = 10.0  # free-space loss weight
    pivot: bool = False  # rotate about the centroid of the frame's observed points (ours; on a small map better from 3 cm / 2 deg in 100 iterations, worse in 10); False: about the camera centre (Co-SLAM)
    keep_best: bool = True  # return the evaluated pose of lowest loss (Co-SLAM's tracking.best); False: the last iterate
    border: int = 20  # pixels at the image border left out, at full resolution (Co-SLAM ignore_edge_W / ignore_edge_H)
    edge_radius: int = 1  # depth-edge stencil: a pixel's 4 neighbours this many (downsampled) pixels away are cast with it
    edge_jump: float = 0.1  # a pixel is near a depth edge (left out) when a neighbour's depth differs by more than this (metres) or is invalid
    max_depth_residual: float = 0.0  # leave out pixels whose depth rendered at the prior pose is more than this off the measured one (metres; ours, as KinectFusion's ICP distance threshold); 0: none (Co-SLAM)
    max_sigma2: float = 0.0  # leave out pixels whose measured surface point (placed by the prior pose) has a map sigma^2 above this (m^2; ours: space no keyframe observed keeps the initial sigma^2, about 3.06); 0: none (Co-SLAM)
    objective: str = "render"  # render (Co-SLAM: the rgb / depth / sdf-band / free-space losses of rays rendered through the map) or surface (ours: point-to-SDF, each usable pixel's measured point placed by the pose should sit on the map's zero level set, residual = its SDF in metres, Huber-weighted; one SDF query per pixel, every usable pool pixel each iteration)
    huber: float = 0.02  # objective=surface: Huber threshold of the point-to-SDF residual (metres); larger residuals are down-weighted by huber / |r|
    min_pixels: int = 64  # a frame with fewer usable pixels is not tracked (the prior pose is kept)
    frontend: str = "icp"  # icp (ours: frame-to-frame projective point-to-plane ICP of a depth grid, mapping.odometry; depth alone does not walk off a good prior as the young map does) or none (Co-SLAM: the map tracker starts from the motion prior)
    backend: str = "none"  # none (the front end's pose is the estimate) or map (Co-SLAM's tracker against the frozen map, iters iterations, from the front end's pose); Co-SLAM: frontend=none, backend=map
    icp_stride: int = 2  # frontend=icp: the grid casts every icp_stride-th pixel of the mapper's camera both ways
    icp_iters: int = 20  # frontend=icp: Gauss-Newton iterations per frame
    icp_max_dist: float = 0.05  # frontend=icp: a point and the reference pixel it projects to are paired only within this (metres)
    icp_huber: float = 0.01  # frontend=icp: Huber threshold of the point-to-plane residual (metres)
    icp_residual_std: float = 0.02  # frontend=icp: the point-to-plane residual's std (metres) in the MAP step against the motion prior: larger than the depth noise, as the residuals are not independent (imperfect normals, grid association); 0.005 lets a plane's noise move the slides it does not fix
    icp_prior_translation: float = 0.01  # frontend=icp: the motion prior's translation std per axis (metres); a direction the view does not constrain (the slide along a wall) keeps the prior
    icp_prior_rotation_deg: float = 1.0  # frontend=icp: the motion prior's rotation std per axis (degrees)
    icp_max_correction: float = 3.0  # frontend=icp: a correction of the prior longer than this many prior stds (rotation or translation) is refused and the prior kept (a wrong minimum; 3: 3 deg / 3 cm)
    icp_normal_radius: int = 1  # frontend=icp: the reference normals' central differences reach this many grid pixels
    icp_smooth: int = 2  # frontend=icp: half width (grid pixels) of the edge-aware box filter on the reference points whose normals replace the raw ones where depth noise bends those (0: raw normals only). Demo orbit, 150 frames, moves noisy by 5 mm / 0.5 deg and 5 mm depth noise: ATE 4.9 cm against 10.2 cm with raw normals only
    icp_smooth_bend_deg: float = 10.0  # frontend=icp: a smoothed normal is used only where its one-sided normals bend less than this (smoothing rounds creases); noise-free demo orbit, 150 frames: ATE 0.31 cm at 10 deg, 0.46 cm at 20 deg, 0.14 cm with raw normals only
    icp_max_bend_deg: float = 20.0  # frontend=icp: a reference pixel whose one-sided normals bend more than this from its central normal (a crease, a corner) is not paired
    icp_interpolate: bool = True  # frontend=icp: pair a point with the reference point and normal interpolated (bilinear) at its projection, all 4 pixels usable; False: the nearest pixel's (KinectFusion)
    icp_min_matches: int = 200  # frontend=icp: with fewer pairs the prior is kept
    icp_keyframes: int = 128  # frontend=icp: slots of the keyframe bank (mapping.odometry_keyframes: after the frame-to-frame alignment each frame is refined against the previous frame and the oldest stored keyframes that overlap it, which bounds frame-to-frame drift; noisy active room, 300 steps: seeds 0-2, ATE 0.61 / 2.75 / 1.36 cm against 11.32 cm frame to frame on seed 0); 0: frame-to-frame only
    icp_keyframe_refs: int = 3  # icp_keyframes > 0: stored keyframes a frame is aligned to with the previous frame (the oldest that overlap it by icp_keyframe_min_overlap)
    icp_keyframe_min_overlap: float = 0.3  # icp_keyframes > 0: a keyframe is aligned to only if this share of the frame's points project onto its returns
    icp_keyframe_translation: float = 0.3  # icp_keyframes > 0: a frame is stored unless a keyframe lies within this many metres and icp_keyframe_rotation_deg of it
    icp_keyframe_rotation_deg: float = 20.0  # icp_keyframes > 0: see icp_keyframe_translation
    icp_keyframe_iters: int = 10  # icp_keyframes > 0: Gauss-Newton iterations of the frame-to-keyframe refinement
    motion_prior: str = "command"  # initial pose: command (the commanded relative move composed onto the last estimate: odometry), velocity (Co-SLAM's constant velocity) or previous


@dataclass(frozen=True)
class NoiseConfig:
    translation_std: float = 0.0  # actuation noise: std (metres) of a Gaussian on each axis of each executed move's translation
    rotation_std_deg: float = 0.0  # actuation noise: std (degrees) of a Gaussian on each axis of each executed move's rotation (axis-angle, camera frame)
    depth_std: float = 0.0  # std (metres) of additive Gaussian noise on each depth return (camera.depth_noise_std: its deprecated alias)
    depth_std_per_m: float = 0.0  # depth-proportional term (Kinect-like): the depth noise std grows by this many metres per metre of depth

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_std(f"noise.{f.name}", getattr(self, f.name))

    @property
    def moves(self) -> bool:
        """Whether executed moves are perturbed (a translation or rotation std > 0)."""
        return self.translation_std > 0 or self.rotation_std_deg > 0


def check_std(name: str, value) -> None:
    """Raise ValueError naming ``name`` unless ``value`` is a finite number >= 0 (a placeholder string passes)."""
    if isinstance(value, str) and value == TRACED_PLACEHOLDER:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
        raise ValueError(f"config field {name} must be a finite number >= 0, got {value!r}")
