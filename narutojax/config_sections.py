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
class Interval:
    """The range a numeric config field accepts: lo..hi, each end closed or open; ``text`` as declared, e.g. "(0, inf)"."""

    lo: float
    hi: float
    lo_closed: bool
    hi_closed: bool
    text: str

    def __contains__(self, value) -> bool:
        above = value >= self.lo if self.lo_closed else value > self.lo
        below = value <= self.hi if self.hi_closed else value < self.hi
        return bool(above and below)


def parse_interval(text: str) -> Interval:
    """``"[0, inf)"``, ``"(0, 1]"``, ... -> Interval; ValueError on anything else."""
    body = text.strip()
    if len(body) < 5 or body[0] not in "[(" or body[-1] not in "])" or body.count(",") != 1:
        raise ValueError(f"not an interval: {text!r} (expected e.g. '[0, inf)')")
    lo, hi = (float(part) for part in body[1:-1].split(","))
    if not lo <= hi:
        raise ValueError(f"empty interval {text!r}")
    return Interval(lo, hi, body[0] == "[", body[-1] == "]", body)


def ranged(default, interval: str):
    """A numeric field: its ``default`` and the ``interval`` it accepts (``parse_interval``), checked when the section is built."""
    return dataclasses.field(default=default, metadata={"range": parse_interval(interval)})


def choice(default: str, choices: str):
    """A string field: its ``default`` and the ``choices`` it accepts ("a|b|c"), checked when the section is built."""
    options = tuple(choices.split("|"))
    if default not in options:
        raise ValueError(f"default {default!r} is not one of {options}")
    return dataclasses.field(default=default, metadata={"choices": options})


def _is_traced(value) -> bool:
    """A traced placeholder, or a JAX value (a tracer inside ``config.with_traced``): not checked here."""
    return (isinstance(value, str) and value == TRACED_PLACEHOLDER) or type(value).__module__.startswith(("jax", "jaxlib"))


def check_fields(section_cfg, section: str) -> None:
    """Raise ValueError naming ``<section>.<field>``, the value and the accepted range or choices for
    the first field of a config section outside what it declares (``ranged`` / ``choice``)."""
    for f in dataclasses.fields(section_cfg):
        value = getattr(section_cfg, f.name)
        if _is_traced(value):
            continue
        if "range" in f.metadata:
            interval = f.metadata["range"]
            number = value.item() if hasattr(value, "item") and not isinstance(value, (int, float)) else value
            if isinstance(number, bool) or not isinstance(number, (int, float)) or math.isnan(number) or number not in interval:
                raise ValueError(f"config field {section}.{f.name} must be in {interval.text}, got {value!r}")
        elif "choices" in f.metadata and value not in f.metadata["choices"]:
            raise ValueError(f"config field {section}.{f.name} must be one of {', '.join(repr(c) for c in f.metadata['choices'])}, got {value!r}")


def section(name: str):
    """Class decorator: a frozen config section whose fields are checked (``check_fields``) whenever
    one is built, ``dataclasses.replace`` included, after the class's own ``__post_init__``."""

    def wrap(cls):
        own = cls.__dict__.get("__post_init__")

        def __post_init__(self):
            if own is not None:
                own(self)
            check_fields(self, name)

        cls.__post_init__ = __post_init__
        out = dataclass(frozen=True)(cls)
        out.SECTION = name
        return out

    return wrap


@section("camera")
class CameraConfig:
    width: int = ranged(1200, "[1, inf)")  # full-resolution image width in pixels (Replica camera)
    height: int = ranged(680, "[1, inf)")  # full-resolution image height in pixels
    fx: float = ranged(600.0, "(0, inf)")  # focal length along x in pixels, at full resolution
    fy: float = ranged(600.0, "(0, inf)")  # focal length along y in pixels, at full resolution
    cx: float = ranged(599.5, "[0, inf)")  # principal point x in pixels, at full resolution
    cy: float = ranged(339.5, "[0, inf)")  # principal point y in pixels, at full resolution
    downsample: int = ranged(1, "[1, inf)")  # integer factor dividing width, height and intrinsics (CPU runs)
    far: float = ranged(5.0, "(0, inf)")  # far plane of ray sampling in metres
    max_depth: float = ranged(10.0, "(0, inf)")  # the sensor reads nothing beyond this range (depth 0)
    min_depth: float = ranged(0.0, "[0, inf)")  # returns closer than this are invalid (depth 0, no evidence; a real sensor's dead zone)
    depth_noise_std: float = ranged(0.0, "[0, inf)")  # deprecated alias of noise.depth_std (an error if both are set)
    shading: bool = False  # multiply colour by a simple headlight Lambert term
    depth_scale: float = ranged(0.0, "[0, inf)")  # depth PNG units per metre of a recorded sequence (narutojax map --sequence); 0: the folder's intrinsics file, else the layout's (TUM 5000, Replica 6553.5)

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


@section("scene")
class SceneConfig:
    spec: str = "procedural:office"  # procedural:<preset>[:<seed>[:<trait>,...]], replica:<scene>, mp3d:<scene> or a mesh path
    data_root: str = ""  # dataset root; empty: $NARUTOJAX_DATA, else ./data
    unit_scale: float = ranged(1.0, "(0, inf)")  # multiply loaded vertex coordinates by this (e.g. 0.001 for mm)
    up_axis: str = choice("z", "x|y|z|auto")  # up axis of the input mesh: x, y or z (rotated to z up), or auto (gravity from the mesh: the floor that furniture stands on, face winding not trusted; narutojax.scenes.gravity)
    align_walls: bool = True  # with up_axis=auto: then turn about the vertical so the dominant walls line up with x and y (the axis-aligned bound fits the room); false: gravity only
    rotation: tuple = ()  # applied after up_axis: 3 Euler angles in degrees (extrinsic x, then y, then z) or a 3x3 matrix; empty: none
    bound_margin: float = ranged(0.1, "[0, inf)")  # margin in metres added to a mesh box when no preset bound exists
    bound: tuple = ()  # explicit ((xmin,xmax),(ymin,ymax),(zmin,zmax)); empty: preset or mesh box


@section("mapping")
class MappingConfig:
    n_levels: int = ranged(16, "[1, inf)")  # hash grid levels
    features_per_level: int = ranged(2, "[1, inf)")  # features stored per level entry
    log2_table_size: int = ranged(16, "[1, 30]")  # log2 of entries per hashed level
    base_resolution: int = ranged(16, "[1, inf)")  # coarsest grid resolution
    finest_voxel: float = ranged(0.02, "(0, inf)")  # finest resolution = int(max_extent / finest_voxel)
    hash_init_scale: float = ranged(1e-4, "[0, inf)")  # grid parameters start uniform in +- this
    encoding_backend: str = choice("auto", "auto|native|xla")  # hash encoding kernel: auto (native C++ on the CPU where built, else XLA), native (C++ FFI, CPU only) or xla (pure JAX, the reference)
    oneblob_bins: int = ranged(16, "[1, inf)")  # OneBlob bins per coordinate
    geo_hidden: int = ranged(32, "[1, inf)")  # hidden width of the geometry MLP
    geo_feat_dim: int = ranged(15, "[0, inf)")  # geometry features passed to the colour MLP (besides the SDF)
    color_hidden: int = ranged(32, "[1, inf)")  # hidden width of the colour MLP
    truncation: float = ranged(0.1, "(0, inf)")  # SDF truncation in metres; network SDF is in these units
    n_stratified: int = ranged(32, "[1, inf)")  # stratified samples per ray in [0, far]
    n_importance: int = ranged(11, "[0, inf)")  # samples per ray in [D - tr, D + tr] (or extra stratified if no depth)
    jitter_band: bool = True  # the n_importance samples jittered in their bins (spec: "jittered"); false: evenly spaced from D - tr to D + tr, ends included (no depth: from 0 to far), as Co-SLAM
    sharpness: float = ranged(10.0, "(0, inf)")  # w = sigmoid(k s) sigmoid(-k s) with k this value
    w_rgb: float = ranged(5.0, "[0, inf)")  # colour loss weight
    w_rgb_no_depth: float = ranged(0.05, "[0, inf)")  # colour loss weight on rays without valid depth
    w_depth: float = ranged(0.1, "[0, inf)")  # depth loss weight
    w_sdf: float = ranged(1000.0, "[0, inf)")  # SDF (band) loss weight
    w_free: float = ranged(10.0, "[0, inf)")  # free-space loss weight
    miss_free_space: bool = True  # a ray with no return within max_depth is free space up to min(far, the bound) (ours); False: no evidence (paper)
    w_smooth: float = ranged(1e-6, "[0, inf)")  # feature smoothness loss weight
    w_uncertainty: float = ranged(0.005, "[0, inf)")  # Kendall uncertainty loss weight
    kendall_geometry: bool = True  # Eq. 8 trains the geometry too (through d_hat and the weights in sigma_hat^2); False: only sigma^2
    smooth_lattice: int = ranged(32, "[1, inf)")  # points per side of the random smoothness lattice
    smooth_spacing: float = ranged(0.1, "(0, inf)")  # lattice spacing in metres
    smooth_margin: float = ranged(0.05, "[0, inf)")  # the smoothness lattice keeps this far inside the bound (metres)
    lr: float = ranged(0.01, "(0, inf)")  # Adam learning rate (grid and decoders)
    beta1: float = ranged(0.9, "[0, 1)")  # Adam beta1
    beta2: float = ranged(0.99, "[0, 1)")  # Adam beta2
    eps: float = ranged(1e-15, "(0, inf)")  # Adam epsilon
    decoder_weight_decay: float = ranged(1e-6, "[0, inf)")  # weight decay on the decoders
    decoder_eps: float = ranged(1e-8, "(0, inf)")  # Adam epsilon of the decoders (Co-SLAM: torch default; 1e-15 is the grid's)
    first_frame_iters: int = ranged(200, "[0, inf)")  # iterations on the first frame
    keyframe_every: int = ranged(5, "[1, inf)")  # a keyframe every this many steps
    keyframe_pixel_ratio: float = ranged(0.05, "(0, 1]")  # share of a keyframe's pixels stored
    map_every: int = ranged(5, "[1, inf)")  # a map update every this many steps
    map_iters: int = ranged(10, "[1, inf)")  # iterations per map update
    bundle_adjust: bool = False  # map updates also refine the keyframe poses and the current frame's (Co-SLAM's global bundle adjustment; the first keyframe stays fixed); every mode: the agent goes on from the refined pose
    ba_lr_rot: float = ranged(1e-3, "[0, inf)")  # bundle_adjust: Adam learning rate of the pose rotations (axis-angle, radians; Co-SLAM mapping lr_rot)
    ba_lr_trans: float = ranged(1e-3, "[0, inf)")  # bundle_adjust: Adam learning rate of the pose translations (metres; Co-SLAM mapping lr_trans)
    n_rays: int = ranged(2048, "[1, inf)")  # rays per iteration from the keyframe database
    min_current_rays: int = ranged(100, "[0, inf)")  # at least this many current-frame rays per iteration
    keyframe_capacity: int = ranged(0, "[0, inf)")  # keyframes kept; 0: steps // keyframe_every + 1
    uncertainty: str = choice("grid", "grid|net")  # uncertainty representation: grid (paper) or net (ablation)
    uncertainty_voxel: float = ranged(0.1, "(0, inf)")  # uncertainty grid voxel size in metres
    uncertainty_init: float = ranged(3.0, "(-inf, inf)")  # raw initial uncertainty (sigma^2 = softplus(u) + min)
    uncertainty_min: float = ranged(0.01, "(0, inf)")  # floor added to softplus(u)
    uncertainty_lr: float = ranged(0.3, "(0, inf)")  # Adam learning rate of the uncertainty grid (tuned on a noisy/clean plane)
    uncertainty_every: int = ranged(5, "[1, inf)")  # the uncertainty optimiser steps every this many iterations
    uncertainty_eps: float = ranged(1e-7, "(0, inf)")  # Adam epsilon of the uncertainty optimiser (damps voxels seen only through tiny weights)
    uncertainty_net_lr: float = ranged(0.01, "(0, inf)")  # Adam learning rate of the Uncertainty Net ablation
    active_rays: bool = True  # active ray sampling (paper section 3.4)
    active_oversample: int = ranged(4, "[1, inf)")  # candidate rays drawn per kept ray
    n_active: int = ranged(500, "[1, inf)")  # most uncertain rays kept
    mesh_voxel: float = ranged(0.02, "(0, inf)")  # marching-cubes lattice spacing in metres (final mesh)
    mesh_sdf_clip: float = ranged(3.0, "(0, inf)")  # cells with |s| >= this (truncation units) are left empty
    mesh_observed_only: bool = True  # the final mesh keeps only faces within truncation of a return of a frame the camera took at any step (narutojax.eval.observed; stop_rule.SurfaceProgress.every_frame_space), as the evaluation culls by every pose; false: the whole extraction (before the second real-scans round)


@section("planning")
class PlanningConfig:
    voxel: float = ranged(0.1, "(0, inf)")  # SDF / uncertainty volume voxel size in metres
    surface_band: float = ranged(0.05, "(0, inf)")  # uncertainty counts where 0 <= SDF < this (metres)
    goal_xy_step: float = ranged(0.2, "(0, inf)")  # goal spacing in x and y (metres)
    goal_z_offsets: tuple = (1.0, 2.0, 3.0)  # goal layers, metres above the bound's floor
    efficient_goal_z_offsets: tuple = (1.0, 1.5, 2.0)  # efficient: its goal layers (metres above the bound's floor) in place of goal_z_offsets, with one at about a camera's height (the 2 m layer looked down on the office from 1.9 m: its low furniture sides were seen late); () = goal_z_offsets
    top_k: int = ranged(300, "[1, inf)")  # most uncertain reachable targets
    target_cell: float = ranged(1.0, "[0, inf)")  # efficient: the top_k targets spread out, each cube of this size (metres) on the lattice gives at most targets_per_cell of them (0: the plain top_k; the paper variant always takes the plain top_k)
    targets_per_cell: int = ranged(2, "[1, inf)")  # efficient, with target_cell > 0: the most targets one cube gives
    efficient_top_k: int = ranged(0, "[-1, inf)")  # efficient, with target_cell > 0: how many targets it keeps: 0 = top_k; -1 = targets_per_cell for each target_cell cube's worth of the lattice's volume, never fewer than top_k (the open-ceiling apartment: 647; the room: 300); on the apartment, 1000 steps, -1 against 0 was inconclusive (docs/HISTORY.md, session 20)
    spread_targets: str = choice("all", "all|frontier")  # efficient, with target_cell > 0: which targets the cap per cube applies to, all or frontier (unexplored space spreads; surface targets keep the plain top_k ranking)
    min_goal_dist: float = ranged(0.5, "[0, inf)")  # a goal-target pair counts beyond this distance
    max_goal_dist: float = ranged(2.0, "(0, inf)")  # and below this distance
    efficient_max_goal_dist: float = ranged(3.5, "[0, inf)")  # efficient: the goal-target range's upper end in place of max_goal_dist (metres; ours: a goal counts the targets it sees up to 3.5 m, so it is chosen for whole walls and rooms, not for the patch within 2 m; 0: max_goal_dist, the paper's 2 m)
    goal_free_sdf: float = ranged(0.08, "[0, inf)")  # a goal is free when SDF >= this at it and its 6 neighbours
    visibility_samples: int = ranged(30, "[2, inf)")  # SDF samples along a goal-target segment (both ends: at least 2)
    n_lookat: int = ranged(10, "[1, inf)")  # look-at points per goal
    rrt_step: float = ranged(0.1, "(0, inf)")  # E-RRT step length
    rrt_extend_steps: int = ranged(10, "[1, inf)")  # fast-tree: steps per extension
    rrt_max_nodes: int = ranged(4096, "[1, inf)")  # node capacity
    rrt_max_iters: int = ranged(2000, "[1, inf)")  # iterations before giving up
    rrt_direct_line: bool = True  # try the straight line to the goal each iteration
    rrt_fast_tree: bool = True  # extend up to rrt_extend_steps per sample
    collision_step: float = ranged(0.02, "(0, inf)")  # segment collision check spacing
    agent_radius: float = ranged(0.05, "[0, inf)")  # agent sphere radius; collision where SDF <= this
    collision_margin: float = ranged(0.03, "[0, inf)")  # map checks need SDF > agent_radius + this: trilinear lookups of a 0.1 m distance volume overestimate clearance near edges and thin legs (seen up to 2 cm)
    max_translation: float = ranged(0.1, "(0, inf)")  # per-step translation limit (metres)
    max_rotation_deg: float = ranged(10.0, "(0, 180]")  # per-step rotation limit (degrees)
    plan_retries: int = ranged(1, "[0, inf)")  # retries before a goal is marked unreachable
    rrt_sample_tries: int = ranged(8, "[1, inf)")  # free-space sampling: uniform candidates per RRT sample, the first free one is used
    max_path_len: int = ranged(1024, "[2, inf)")  # path buffer capacity (nodes); a longer path counts as a failed plan
    reachability: str = choice("lattice", "lattice|rrt")  # reachability filter: lattice (flood fill of the free voxel lattice) or rrt (full-volume RRT)
    reach_max_nodes: int = ranged(16384, "[1, inf)")  # node capacity of the full-volume RRT behind the reachability mask
    reach_max_iters: int = ranged(8192, "[1, inf)")  # iterations of the full-volume RRT
    reach_radius: float = ranged(0.1, "(0, inf)")  # a voxel farther than this from every full-volume RRT node is unreachable (one step)
    target_ties: str = choice("nearest", "nearest|index")  # equal-sigma^2 targets (never observed) ranked: nearest (toward the agent, ours) or index (the reference's flat order)
    visibility_lookup: str = choice("nearest", "nearest|trilinear")  # SDF lookup along goal-target segments: nearest (the reference) or trilinear
    goal_batch: int = ranged(256, "[1, inf)")  # goals per lax.map batch of the aggregation (bounds memory)
    pair_capacity: float = ranged(0.2, "(0, 1]")  # share of a batch's goal-target pairs whose visibility is tested compactly (more: dense)
    stay_steps: int = ranged(5, "[0, inf)")  # after a failed plan, Stay this many steps before planning again (a map update comes every 5)
    escape: bool = True  # when the map puts the agent in its collision zone, first move to the nearest free lattice point (ours; False: plan anyway, the paper)
    escape_max_dist: float = ranged(1.0, "(0, inf)")  # the escape target lies within this distance (metres); none there: Stay
    variant: str = choice("paper", "paper|efficient")  # planner: paper (the paper's targets, with the fidelity fixes) or efficient (ours: observation counts, retiring targets, frontiers, travel cost)
    view_hfov_deg: float = ranged(90.0, "(0, 180)")  # efficient: horizontal field of view of the planner's camera model (the Replica camera)
    view_vfov_deg: float = ranged(59.0, "(0, 180)")  # efficient: vertical field of view of the planner's camera model
    view_range: float = ranged(5.0, "(0, inf)")  # efficient: observation range on the map (the mapper's far)
    lookat_view_share: float = ranged(0.7, "(0, 1]")  # efficient: a look-at point counts as seen once it lies within this share of the half fields of view (within view_range, with a line of sight on the map): the agent turns until it is in view, not until it faces it
    lookat_views: int = ranged(1, "[0, inf)")  # efficient: look-at points are taken among the targets that this many views from the goal see (greedy cover by value; the agent turns to the first on the way; 0: the goal's n_lookat most uncertain targets, the paper)
    lookat_view_gain: float = ranged(0.25, "[0, 1]")  # efficient: a second (third ...) view counts only if it adds at least this share of the first view's value
    turn_goals: int = ranged(0, "[0, inf)")  # efficient: the best this many goals of a search are re-weighted by the steps their visit takes, max(travel, turning to their look-at views) at the motion limits, and by the share of their value those views cover (information per step of turning too; 0: travel only)
    min_goal_travel: float = ranged(1.0, "[0, inf)")  # efficient: a goal at least this far from the agent is preferred whenever one scores (look on the way, not turn in place again: 10 steps of travel give 100 deg of turning; 0: none)
    view_rays: tuple = (48, 28)  # efficient: rays (across, down) cast through the map each step for the observation counts (1.9 deg apart: about one voxel at 3 m, so what a frame sees is counted observed)
    counts_from: str = choice("map", "map|sensor")  # efficient: the observation counts' rays end at the map's first surface (map) or at the depth the simulator measures for the same pixels, cast every step (sensor; the counts' grid is then the camera's own)
    retire_after: int = ranged(30, "[1, inf)")  # efficient: a target observed this many steps without its sigma^2 dropping is retired
    revisit_factor: float = ranged(0.25, "[0, 1]")  # efficient: the score of a goal within 0.5 m of a goal planned before is multiplied by this (a viewpoint used once has given most of what it sees; 1: none)
    pending_steps: int = ranged(10, "[0, inf)")  # efficient: a surface target observed within this many steps is no target yet (the map has not trained on those frames: two map updates); 0: none
    seen_halving: float = ranged(5.0, "[0, inf)")  # efficient: a surface target observed n times is worth sigma^2 / (1 + n / this): coverage first, the map's learning after (0: sigma^2, no discount, as before session 18)
    retire_ratio: float = ranged(0.8, "[0, 1]")  # efficient: "not dropping" = sigma^2 still >= this share of its value at the first observation
    region_size: float = ranged(1.0, "(0, inf)")  # efficient: diminishing returns, a goal's score sums sqrt(region sum) over target regions of this size (metres)
    travel_scale: float = ranged(3.0, "(0, inf)")  # efficient: goal scores are divided by 1 + distance / this (metres)
    travel_metric: str = choice("geodesic", "geodesic|euclidean")  # efficient: the distance in the travel cost: geodesic (shortest free lattice path from the agent; a goal the flood fill never reaches scores 0) or euclidean
    egress_open_dirs: int = ranged(3, "[0, 4]")  # efficient: the flood fill leaves out lattice points from which this many of the 4 horizontal axis directions run through observed free space out of the bound (the map's side of the egress guard: above the walls of a scan without a ceiling); 0: none
    remember_refusals: bool = True  # a waypoint the simulator refused (GT geometry or the egress guard) is solid on the planner's map for the rest of the run (ours; False: Stay and replan, which may plan the same move again)
    goals_reachable: bool = True  # a goal counts only where the reachability mask holds at it (ours: the paper filters the targets and lets the E-RRT fail on goals outside the navigable space, then bans them); False: the paper
    path_planner: str = choice("auto", "auto|errt|lattice")  # path to the goal: errt (the paper's E-RRT), lattice (shortest free lattice path, shortcut; ours) or auto (errt for variant paper, lattice for efficient)
    no_goal_look_around: bool = True  # when no goal scores, turn in place through n_lookat views around the vertical (ours); False: Stay (paper)
    ban_map_updates: int = ranged(10, "[0, inf)")  # a goal whose plan failed from a free start is banned for this many map updates (0: for good, the paper)


@section("loop")
class LoopConfig:
    steps: int = ranged(2000, "[0, inf)")  # active steps
    seed: int = ranged(0, "[0, inf)")  # PRNG seed (start pose, sampling)
    trials: int = ranged(1, "[1, inf)")  # trials per scene (the paper: 5)
    chunk: int = ranged(50, "[1, inf)")  # steps per lax.scan chunk between host I/O
    checkpoint_every: int = ranged(500, "[0, inf)")  # orbax checkpoint every this many steps (0: only at the end)
    snapshot_every: int = ranged(0, "[0, inf)")  # mesh snapshot (5 cm) every this many steps (0: never)
    ablation: str = choice("", "|no-active-rays|uncertainty-net")  # "", no-active-rays or uncertainty-net
    eval_points: int = ranged(200_000, "[1, inf)")  # points sampled per mesh for the metrics
    start: tuple = ()  # start pose (x, y, z) or (x, y, z, yaw_deg) in metres / degrees (yaw about +z from +x; level view); empty: sampled from the seed
    start_clearance: float = ranged(0.3, "[0, inf)")  # a sampled start keeps this far from every face (metres)
    start_hit_ratio: float = ranged(0.9, "[0, 1]")  # a sampled start needs this share of its horizontal panorama's rays (+-30 deg) to hit (open scans: lower it)
    stop_when_done: bool = False  # end the run early, saying so, when it is done (checked after each chunk): its observed surface grew by less than done_growth over done_window steps, or no target is left above done_sigma2 (narutojax.stop_rule); true by default for a mesh file scene (config.assemble)
    done_sigma2: float = ranged(0.05, "(0, inf)")  # with stop_when_done: the largest target sigma^2 (planner's targets_left) below which the scene counts as done
    done_window: int = ranged(100, "[1, inf)")  # steps over which the observed surface's growth is measured (narutojax.stop_rule; reported whether or not the run stops)
    done_cells: int = ranged(10, "[0, inf)")  # a run is done when its observed surface (20 cm cells with a return) gained fewer than this many cells (10: 0.4 m^2) over done_window steps (0: off)
    done_growth: float = ranged(0.0, "[0, 1]")  # ... or by less than this share of itself (0: off; the share rule stopped a large scene early: see done_cells)
    egress_max_escape: float = ranged(0.5, "[0, 1]")  # GT egress guard: a move may not end where more than this share of the horizontal panorama's rays escape, or outside the bound (1: bound only)


@section("tracking")
class TrackingConfig:
    enabled: bool = False  # track each frame's pose with the map frozen (Neural SLAM); False: the agent's pose is what it commanded
    iters: int = ranged(10, "[1, inf)")  # optimiser iterations per frame (Co-SLAM Replica: 10)
    optimizer: str = choice("adam", "adam|gauss_newton")  # adam (Co-SLAM: lr_rot / lr_trans; 10 steps move at most about 1 cm) or gauss_newton (ours: a damped Gauss-Newton step on the same losses' residuals each iteration; meets the oracle thresholds on a converged map, but on a young map it follows the map's errors: 3.5 cm off a perfect prior at the demo orbit's first tracked frame)
    gn_damping: float = ranged(0.01, "[0, inf)")  # gauss_newton: Levenberg-Marquardt damping, a share of the normal matrix's diagonal added to it
    gn_degenerate: float = ranged(0.0, "[0, 1)")  # gauss_newton: no step along the normal matrix's eigen-directions whose eigenvalue is below this share of the largest (ours: degeneracy-aware steps; a view of a plane fixes 3 of the 6 directions); 0: every direction, the damped step
    gn_max_step: float = ranged(0.05, "(0, inf)")  # gauss_newton: an iteration's step is scaled down to at most this (radians of rotation, metres of translation)
    n_pixels: int = ranged(1024, "[1, inf)")  # pixels rendered per iteration (Co-SLAM: 1024)
    pool_pixels: int = ranged(2048, "[1, inf)")  # pixels cast per tracked frame (each with its depth-edge stencil); every iteration draws n_pixels of the usable ones
    lr_rot: float = ranged(1e-3, "[0, inf)")  # optimizer=adam: learning rate of the rotation update (axis-angle, radians; Co-SLAM Replica 1e-3)
    lr_trans: float = ranged(1e-3, "[0, inf)")  # optimizer=adam: learning rate of the translation update (metres; Co-SLAM Replica 1e-3)
    w_rgb: float = ranged(5.0, "[0, inf)")  # colour loss weight (Co-SLAM tracks with its training weights)
    w_depth: float = ranged(0.1, "[0, inf)")  # depth loss weight
    w_sdf: float = ranged(1000.0, "[0, inf)")  # SDF (band) loss weight
    w_free: float = ranged(10.0, "[0, inf)")  # free-space loss weight
    pivot: bool = False  # rotate about the centroid of the frame's observed points (ours; on a small map better from 3 cm / 2 deg in 100 iterations, worse in 10); False: about the camera centre (Co-SLAM)
    keep_best: bool = True  # return the evaluated pose of lowest loss (Co-SLAM's tracking.best); False: the last iterate
    border: int = ranged(20, "[0, inf)")  # pixels at the image border left out, at full resolution (Co-SLAM ignore_edge_W / ignore_edge_H)
    edge_radius: int = ranged(1, "[1, inf)")  # depth-edge stencil: a pixel's 4 neighbours this many (downsampled) pixels away are cast with it
    edge_jump: float = ranged(0.1, "(0, inf)")  # a pixel is near a depth edge (left out) when a neighbour's depth differs by more than this (metres) or is invalid
    max_depth_residual: float = ranged(0.0, "[0, inf)")  # leave out pixels whose depth rendered at the prior pose is more than this off the measured one (metres; ours, as KinectFusion's ICP distance threshold); 0: none (Co-SLAM)
    max_sigma2: float = ranged(0.0, "[0, inf)")  # leave out pixels whose measured surface point (placed by the prior pose) has a map sigma^2 above this (m^2; ours: space no keyframe observed keeps the initial sigma^2, about 3.06); 0: none (Co-SLAM)
    objective: str = choice("render", "render|surface")  # render (Co-SLAM: the rgb / depth / sdf-band / free-space losses of rays rendered through the map) or surface (ours: point-to-SDF, each usable pixel's measured point placed by the pose should sit on the map's zero level set, residual = its SDF in metres, Huber-weighted; one SDF query per pixel, every usable pool pixel each iteration)
    huber: float = ranged(0.02, "(0, inf)")  # objective=surface: Huber threshold of the point-to-SDF residual (metres); larger residuals are down-weighted by huber / |r|
    min_pixels: int = ranged(64, "[1, inf)")  # a frame with fewer usable pixels is not tracked (the prior pose is kept)
    frontend: str = choice("icp", "icp|none")  # icp (ours: frame-to-frame projective point-to-plane ICP of a depth grid, mapping.odometry; depth alone does not walk off a good prior as the young map does) or none (Co-SLAM: the map tracker starts from the motion prior)
    backend: str = choice("none", "none|map")  # none (the front end's pose is the estimate) or map (Co-SLAM's tracker against the frozen map, iters iterations, from the front end's pose); Co-SLAM: frontend=none, backend=map
    icp_stride: int = ranged(2, "[1, inf)")  # frontend=icp: the grid casts every icp_stride-th pixel of the mapper's camera both ways
    icp_iters: int = ranged(20, "[1, inf)")  # frontend=icp: Gauss-Newton iterations per frame
    icp_max_dist: float = ranged(0.05, "(0, inf)")  # frontend=icp: a point and the reference pixel it projects to are paired only within this (metres)
    icp_huber: float = ranged(0.01, "(0, inf)")  # frontend=icp: Huber threshold of the point-to-plane residual (metres)
    icp_residual_std: float = ranged(0.02, "[0, inf)")  # frontend=icp: the point-to-plane residual's std (metres) in the MAP step against the motion prior: larger than the depth noise, as the residuals are not independent (imperfect normals, grid association); 0.005 lets a plane's noise move the slides it does not fix
    icp_prior_translation: float = ranged(0.0, "[0, inf)")  # frontend=icp: the motion prior's translation std per axis (metres); a direction the view does not constrain (the slide along a wall) keeps the prior; 0: from the noise model (hypot of 1 cm and the actuation noise of the step's move, tracking.odometry.prior_std)
    icp_prior_rotation_deg: float = ranged(0.0, "[0, inf)")  # frontend=icp: the motion prior's rotation std per axis (degrees); 0: from the noise model (hypot of 1 deg and the actuation noise of the step's move)
    icp_max_correction: float = ranged(3.0, "(0, inf)")  # frontend=icp: a correction of the prior longer than this many prior stds (rotation or translation) is refused and the prior kept (a wrong minimum; 3: 3 deg / 3 cm)
    icp_normal_radius: int = ranged(1, "[1, inf)")  # frontend=icp: the reference normals' central differences reach this many grid pixels
    icp_smooth: int = ranged(2, "[0, inf)")  # frontend=icp: half width (grid pixels) of the edge-aware box filter on the reference points whose normals replace the raw ones where depth noise bends those (0: raw normals only). Demo orbit, 150 frames, moves noisy by 5 mm / 0.5 deg and 5 mm depth noise: ATE 4.9 cm against 10.2 cm with raw normals only
    icp_smooth_bend_deg: float = ranged(10.0, "[0, 180]")  # frontend=icp: a smoothed normal is used only where its one-sided normals bend less than this (smoothing rounds creases); noise-free demo orbit, 150 frames: ATE 0.31 cm at 10 deg, 0.46 cm at 20 deg, 0.14 cm with raw normals only
    icp_max_bend_deg: float = ranged(20.0, "(0, 180]")  # frontend=icp: a reference pixel whose one-sided normals bend more than this from its central normal (a crease, a corner) is not paired
    icp_interpolate: bool = True  # frontend=icp: pair a point with the reference point and normal interpolated (bilinear) at its projection, all 4 pixels usable; False: the nearest pixel's (KinectFusion)
    icp_min_matches: int = ranged(200, "[1, inf)")  # frontend=icp: with fewer pairs the prior is kept
    icp_keyframes: int = ranged(128, "[0, inf)")  # frontend=icp: slots of the keyframe bank (tracking.keyframe_bank: after the frame-to-frame alignment each frame is refined against the previous frame and the oldest stored keyframes that overlap it, which bounds frame-to-frame drift; noisy active room, 300 steps: seeds 0-2, ATE 0.61 / 2.75 / 1.36 cm against 11.32 cm frame to frame on seed 0); 0: frame-to-frame only
    icp_keyframe_refs: int = ranged(3, "[1, inf)")  # icp_keyframes > 0: stored keyframes a frame is aligned to with the previous frame (the oldest that overlap it by icp_keyframe_min_overlap)
    icp_keyframe_min_overlap: float = ranged(0.3, "[0, 1]")  # icp_keyframes > 0: a keyframe is aligned to only if this share of the frame's points project onto its returns
    icp_keyframe_translation: float = ranged(0.3, "[0, inf)")  # icp_keyframes > 0: a frame is stored unless a keyframe lies within this many metres and icp_keyframe_rotation_deg of it
    icp_keyframe_rotation_deg: float = ranged(20.0, "[0, inf)")  # icp_keyframes > 0: see icp_keyframe_translation
    icp_keyframe_iters: int = ranged(10, "[1, inf)")  # icp_keyframes > 0: Gauss-Newton iterations of the frame-to-keyframe refinement
    icp_keyframe_replace: bool = False  # icp_keyframes > 0: a full bank replaces its most redundant keyframe (the one nearest another; never the first) with a novel frame, instead of storing nothing (tracking.keyframe_bank; not yet measured on long runs)
    motion_prior: str = choice("command", "command|velocity|previous")  # initial pose: command (the commanded relative move composed onto the last estimate: odometry), velocity (Co-SLAM's constant velocity) or previous


@section("noise")
class NoiseConfig:
    translation_std: float = ranged(0.0, "[0, inf)")  # actuation noise: std (metres) of a Gaussian on each axis of each executed move's translation
    rotation_std_deg: float = ranged(0.0, "[0, inf)")  # actuation noise: std (degrees) of a Gaussian on each axis of each executed move's rotation (axis-angle, camera frame)
    depth_std: float = ranged(0.0, "[0, inf)")  # std (metres) of additive Gaussian noise on each depth return (camera.depth_noise_std: its deprecated alias)
    depth_std_per_m: float = ranged(0.0, "[0, inf)")  # depth-proportional term (Kinect-like): the depth noise std grows by this many metres per metre of depth
    translation_std_per_m: float = ranged(0.0, "[0, inf)")  # actuation noise growing with the move: per-axis std (metres) per metre of the commanded translation, added in variance to translation_std (a wheel's slip)
    rotation_std_per_deg: float = ranged(0.0, "[0, inf)")  # actuation noise growing with the turn: per-axis std (degrees) per degree of the commanded rotation, added in variance to rotation_std_deg

    @property
    def moves(self) -> bool:
        """Whether executed moves are perturbed (a translation or rotation std > 0, per step or per unit of motion)."""
        return self.translation_std > 0 or self.rotation_std_deg > 0 or self.translation_std_per_m > 0 or self.rotation_std_per_deg > 0
