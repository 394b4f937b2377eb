"""Configuration: frozen dataclasses, one field one comment, presets, JSON and ``--set`` overrides.

Every value defaults to SPEC (``../shared/SPEC.md``). Configs are hashable, so a whole config can
be a static argument of a jitted function. Components take the sub-config they need as an argument;
nothing reads a global config.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path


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
    up_axis: str = "z"  # up axis of the input mesh: x, y or z (rotated to z up), or auto (gravity from the mesh's floor plane)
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
    spread_targets: str = "all"  # efficient, with target_cell > 0: which targets the cap per cube applies to, all or frontier (unexplored space spreads; surface targets keep the plain top_k ranking)
    min_goal_dist: float = 0.5  # a goal-target pair counts beyond this distance
    max_goal_dist: float = 2.0  # and below this distance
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
    lookat_views: int = 2  # efficient: look-at points are taken among the targets that this many views from the goal see (greedy cover by value; 0: the goal's n_lookat most uncertain targets, the paper)
    lookat_view_gain: float = 0.25  # efficient: a second (third ...) view counts only if it adds at least this share of the first view's value
    min_goal_travel: float = 0.5  # efficient: a goal at least this far from the agent is preferred whenever one scores (look on the way, not turn in place again; 0: none)
    view_rays: tuple = (24, 14)  # efficient: rays (across, down) cast through the map each step for the observation counts
    counts_from: str = "map"  # efficient: the observation counts' rays end at the map's first surface (map) or at the depth the simulator measures for the same pixels, cast every step (sensor; the counts' grid is then the camera's own)
    retire_after: int = 30  # efficient: a target observed this many steps without its sigma^2 dropping is retired
    revisit_factor: float = 0.25  # efficient: the score of a goal within 0.5 m of a goal planned before is multiplied by this (a viewpoint used once has given most of what it sees; 1: none)
    pending_steps: int = 10  # efficient: a surface target observed within this many steps is no target yet (the map has not trained on those frames: two map updates); 0: none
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
    min_pixels: int = 64  # a frame with fewer usable pixels is not tracked (the prior pose is kept)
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


@dataclass(frozen=True)
class Config:
    name: str = "replica"  # preset name
    camera: CameraConfig = field(default_factory=CameraConfig)  # the RGB-D camera
    scene: SceneConfig = field(default_factory=SceneConfig)  # which scene and how to load it
    mapping: MappingConfig = field(default_factory=MappingConfig)  # the neural map
    planning: PlanningConfig = field(default_factory=PlanningConfig)  # goals, E-RRT, motion
    loop: LoopConfig = field(default_factory=LoopConfig)  # the active loop
    tracking: TrackingConfig = field(default_factory=TrackingConfig)  # camera tracking (Neural SLAM)
    noise: NoiseConfig = field(default_factory=NoiseConfig)  # actuation and depth noise of the simulator

    def __post_init__(self):
        check_std("camera.depth_noise_std", self.camera.depth_noise_std)
        if _positive(self.camera.depth_noise_std) and _positive(self.noise.depth_std):
            raise ValueError(
                f"config fields camera.depth_noise_std ({self.camera.depth_noise_std}) and noise.depth_std ({self.noise.depth_std}) are both set; "
                "camera.depth_noise_std is a deprecated alias of noise.depth_std: set only noise.depth_std"
            )


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and value > 0


def depth_noise(config: Config) -> tuple[float, float]:
    """The simulator's depth noise of ``config``: (std in metres, extra std per metre of depth);
    ``noise.depth_std``, or its deprecated alias ``camera.depth_noise_std``."""
    std = config.noise.depth_std if config.noise.depth_std > 0 else config.camera.depth_noise_std
    return float(std), float(config.noise.depth_std_per_m)


# ----------------------------------------------------------------------------- traced fields

# Continuous settings that change no shape, no Python branch and no static argument: the compiled
# loop takes them as data (``LoopState.knobs``), so runs that differ only in them (a sweep over a
# loss weight) share one compiled program. Each is used only arithmetically inside jitted code.
# Left out: beta1 / beta2 (optax computes 1 - beta from them: a Python float gives the
# float64-then-rounded value, a float32 tracer another rounding), the init-only values
# (hash_init_scale, uncertainty_init: the eager init reads them) and uncertainty_min (the host's
# uncertainty file reads it from the field), and every planning field (goal_search takes
# the planning config as a static argument). docs/ARCHITECTURE.md, "Traced settings".
TRACED_FIELDS: dict[str, tuple[str, ...]] = {
    "mapping": (
        "w_rgb", "w_rgb_no_depth", "w_depth", "w_sdf", "w_free", "w_smooth", "w_uncertainty",
        "lr", "eps", "decoder_eps", "decoder_weight_decay", "uncertainty_lr", "uncertainty_net_lr", "uncertainty_eps",
        "sharpness", "truncation", "smooth_spacing", "smooth_margin",
    ),
}
TRACED_PLACEHOLDER = "<traced>"  # what ``untraced`` puts in place of a traced value (a cache key, never a setting)
_SECTION_CLASSES = {
    "camera": CameraConfig, "scene": SceneConfig, "mapping": MappingConfig, "planning": PlanningConfig, "loop": LoopConfig,
    "tracking": TrackingConfig, "noise": NoiseConfig,
}


def traced_values(config: Config) -> dict[str, dict[str, float]]:
    """The values of ``config``'s traced fields: {section: {field: float}} (``TRACED_FIELDS``)."""
    return {section: {name: float(getattr(getattr(config, section), name)) for name in names} for section, names in TRACED_FIELDS.items()}


def with_traced(section_cfg, values: dict):
    """A copy of one section's config (e.g. a ``MappingConfig``) whose traced fields hold ``values``
    (``{field: value}``, e.g. float32 tracers inside a jitted function; fields not given keep theirs).
    Such a copy is not hashable while it holds tracers: it must not become a static argument.
    -> the section's config; ValueError names a field that is not traced."""
    section = next((s for s, cls in _SECTION_CLASSES.items() if isinstance(section_cfg, cls)), None)
    allowed = TRACED_FIELDS.get(section, ())
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(f"with_traced: {type(section_cfg).__name__} field(s) {', '.join(unknown)} are not traced; traced: {', '.join(allowed) or 'none'}")
    return dataclasses.replace(section_cfg, **values)


def untraced(config: Config) -> Config:
    """``config`` with every traced field set to ``TRACED_PLACEHOLDER``: equal for configs that differ
    only in traced values (the compiled loop's cache key). Not a config to run."""
    sections = {section: dataclasses.replace(getattr(config, section), **{name: TRACED_PLACEHOLDER for name in names}) for section, names in TRACED_FIELDS.items()}
    return dataclasses.replace(config, **sections)


# ----------------------------------------------------------------------------- presets


def replica(scene: str = "office0") -> Config:
    """The paper's Replica protocol: 2000 steps, 1200 x 680 camera."""
    return Config(name="replica", scene=SceneConfig(spec=f"replica:{scene}"), loop=LoopConfig(steps=2000))


def mp3d(scene: str) -> Config:
    """The paper's Matterport3D protocol: 5000 steps."""
    return Config(name="mp3d", scene=SceneConfig(spec=f"mp3d:{scene}"), loop=LoopConfig(steps=5000))


def demo() -> Config:
    """A CPU-sized run of the full method on a built-in procedural scene."""
    return Config(
        name="demo",
        camera=CameraConfig(downsample=4),
        scene=SceneConfig(spec="procedural:room"),
        mapping=MappingConfig(first_frame_iters=100, mesh_voxel=0.03),
        loop=LoopConfig(steps=300, chunk=25, checkpoint_every=100, snapshot_every=100),
    )


def debug() -> Config:
    """The smallest config that exercises every part; for tests and notebooks."""
    return Config(
        name="debug",
        camera=CameraConfig(downsample=10),
        scene=SceneConfig(spec="procedural:room:1"),
        mapping=MappingConfig(
            log2_table_size=12,
            n_rays=256,
            min_current_rays=32,
            first_frame_iters=20,
            map_iters=4,
            n_active=64,
            mesh_voxel=0.05,
            smooth_lattice=8,
        ),
        planning=PlanningConfig(top_k=64, rrt_max_nodes=1024, rrt_max_iters=400),
        loop=LoopConfig(steps=20, chunk=10, checkpoint_every=10, eval_points=20_000),
    )


PRESETS = {"replica": replica, "mp3d": mp3d, "demo": demo, "debug": debug}
ABLATIONS = ("", "no-active-rays", "uncertainty-net")


def apply_ablation(config: Config) -> Config:
    """Fold ``loop.ablation`` into the mapping config: no-active-rays turns active ray sampling
    off, uncertainty-net swaps the uncertainty grid for the MLP (the paper's ablation rows)."""
    ablation = config.loop.ablation
    if ablation not in ABLATIONS:
        raise ValueError(f"loop.ablation: unknown ablation {ablation!r}; known: no-active-rays, uncertainty-net")
    if ablation == "no-active-rays":
        return dataclasses.replace(config, mapping=dataclasses.replace(config.mapping, active_rays=False))
    if ablation == "uncertainty-net":
        return dataclasses.replace(config, mapping=dataclasses.replace(config.mapping, uncertainty="net"))
    return config


# ----------------------------------------------------------------------------- (de)serialisation


def to_dict(config) -> dict:
    """A JSON-ready nested dict of a config dataclass."""
    return dataclasses.asdict(config)


def _coerce(value, annotation, where: str):
    """Convert a JSON / command-line value to the field's type, or raise naming the field."""
    origin = typing.get_origin(annotation)
    try:
        if annotation is bool:
            if isinstance(value, str):
                low = value.strip().lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if annotation is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if annotation is float:
            out = float(value)
            if not math.isfinite(out):
                raise ValueError(value)
            return out
        if annotation is str:
            return str(value)
        if annotation is tuple or origin is tuple:
            if isinstance(value, str):
                value = json.loads(value) if value.strip() else []
            return _to_tuple(value)
    except (TypeError, ValueError, json.JSONDecodeError) as err:
        hint = " (a JSON list, e.g. [1.0, 2.0])" if annotation is tuple or typing.get_origin(annotation) is tuple else ""
        raise ValueError(f"config field {where}: cannot use {value!r} as {getattr(annotation, '__name__', annotation)}{hint}") from err
    return value


def _to_tuple(value):
    if isinstance(value, (list, tuple)):
        return tuple(_to_tuple(v) for v in value)
    return value


def from_dict(data: dict, cls=Config, where: str = ""):
    """Build a config dataclass from a (possibly partial) nested dict; unknown keys are errors."""
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        path = f"{where}{key}"
        if key not in known:
            raise ValueError(f"unknown config field {path!r}; known: {', '.join(sorted(known))}")
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ValueError(f"config field {path} must be a mapping, got {value!r}")
            kwargs[key] = from_dict(value, hint, path + ".")
        else:
            kwargs[key] = _coerce(value, hint, path)
    return cls(**kwargs)


DERIVED_KEY = "derived"  # config.json's section of values a run derived (not read back as config)


def save(config: Config, path: str | Path, derived: dict | None = None) -> None:
    """Write a config as JSON; ``derived`` (JSON-ready, e.g. the scene's applied 4x4
    ``scene_to_world``) goes under the top-level key ``derived``, which ``load`` skips."""
    data = to_dict(config)
    if derived:
        data[DERIVED_KEY] = derived
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def load_derived(path: str | Path) -> dict:
    """The ``derived`` section of a config.json ({} when it has none)."""
    return dict(json.loads(Path(path).read_text()).get(DERIVED_KEY, {}))


def load(path: str | Path) -> Config:
    """Read a config written by ``save``; a clear error names the file on bad content."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"config file {path} is not valid JSON: {err}") from err
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != DERIVED_KEY}
    try:
        return from_dict(data)
    except ValueError as err:
        raise ValueError(f"config file {path}: {err}") from err


def override(config, assignments: typing.Iterable[str]):
    """Apply ``section.field=value`` strings, e.g. ``camera.downsample=4``; returns a new config."""
    for assignment in assignments:
        if "=" not in assignment:
            raise ValueError(f"override {assignment!r} must look like section.field=value")
        key, raw = assignment.split("=", 1)
        config = _set_path(config, key.strip().split("."), raw, key.strip())
    return config


def _set_path(obj, parts: list[str], raw: str, full: str):
    name = parts[0]
    known = {f.name for f in dataclasses.fields(obj)}
    if name not in known:
        raise ValueError(f"unknown config field {full!r}; {type(obj).__name__} has: {', '.join(sorted(known))}")
    current = getattr(obj, name)
    if len(parts) == 1:
        if dataclasses.is_dataclass(current):
            raise ValueError(f"config field {full!r} is a section; set one of its fields")
        hint = typing.get_type_hints(type(obj))[name]
        return dataclasses.replace(obj, **{name: _coerce(raw, hint, full)})
    if not dataclasses.is_dataclass(current):
        raise ValueError(f"config field {'.'.join(full.split('.')[:1])!r} has no sub-fields")
    return dataclasses.replace(obj, **{name: _set_path(current, parts[1:], raw, full)})


# ----------------------------------------------------------------------------- assembly


def assemble(spec: str | None, preset: str | None = None, overrides: typing.Iterable[str] = (), ablation: str | None = None, **loop_fields) -> Config:
    """The one way a run's Config is put together (CLI, sweep, experiments, notebooks).

    In this order: the preset (None: ``replica`` / ``mp3d`` for ``replica:`` / ``mp3d:`` specs, else
    ``demo``; ``replica`` and ``mp3d`` take the scene name after the colon), the scene ``spec``
    (None or "": the preset's own scene), ``loop_fields`` (``LoopConfig`` fields, e.g. ``steps=50``,
    ``seed=1``; None values are skipped, so absent command-line flags can be passed through),
    ``ablation`` (None: keep ``loop.ablation``), then the ``--set`` ``overrides``
    (``section.field=value``; they come last, so they win), and ``apply_ablation`` folds
    ``loop.ablation`` into the mapping fields. -> Config; ValueError names an unknown preset,
    loop field, override or ablation.
    """
    kind = spec.split(":", 1)[0] if spec else ""
    preset = preset or (kind if kind in ("replica", "mp3d") else "demo")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    if preset in ("replica", "mp3d"):
        if not spec and preset == "mp3d":
            raise ValueError("the mp3d preset needs a scene: give a spec such as mp3d:<id>")
        config = PRESETS[preset](spec.split(":", 1)[-1]) if spec else PRESETS[preset]()
    else:
        config = PRESETS[preset]()
    if spec:
        config = dataclasses.replace(config, scene=dataclasses.replace(config.scene, spec=spec))
    known = {f.name for f in dataclasses.fields(LoopConfig)}
    unknown = sorted(set(loop_fields) - known)
    if unknown:
        raise ValueError(f"unknown loop field(s) {', '.join(unknown)}; LoopConfig has: {', '.join(sorted(known))}")
    loop = dataclasses.replace(config.loop, **{k: v for k, v in loop_fields.items() if v is not None})
    if ablation is not None:
        loop = dataclasses.replace(loop, ablation=ablation)
    config = override(dataclasses.replace(config, loop=loop), overrides)
    return apply_ablation(config)
