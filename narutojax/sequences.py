"""Recorded RGB-D sequences for passive mapping (``narutojax map --sequence DIR``): two folder layouts.

- TUM RGB-D: ``DIR/rgb.txt`` and ``DIR/depth.txt`` (``timestamp relative/path`` lines, ``#`` comments),
  ``DIR/groundtruth.txt`` optional (``timestamp tx ty tz qx qy qz qw``); depth PNGs 16-bit with
  5000 units per metre. RGB and depth, then the frames and the GT, are paired by nearest timestamp
  within ``max_time_diff`` (0.02 s), one to one, as TUM's ``associate.py`` does (``associate``);
  with a GT file, frames without a GT pose that close are left out.
- NICE-SLAM Replica frames: ``DIR/results/frame%06d.jpg``, ``DIR/results/depth%06d.png`` (16-bit,
  6553.5 units per metre), ``DIR/traj.txt`` optional (one camera-to-world 4x4 per line, 16 numbers,
  row-major). Timestamps are the frame numbers.

Poses: both layouts store camera-to-world poses with OpenCV camera axes (x right, y down, z forward:
TUM's optical frame, NICE-SLAM's traj.txt), which is narutojax's convention (``geometry``), so the
conversion is only the quaternion's reordering (TUM's (qx, qy, qz, qw) to a rotation matrix,
``tum_pose``) or the reshape (``replica_pose``). The sequence's world frame is kept as it is (the
TUM motion-capture frame; the Replica mesh frame, z up like narutojax's world).

Intrinsics (``read_intrinsics``): from ``DIR/camera.yaml`` (or ``.yml``) or ``DIR/intrinsics.json``
when present (flat keys fx, fy, cx, cy, width, height and optional depth_scale, or under a
``camera`` / ``cam`` section; NICE-SLAM's W / H / png_depth_scale are understood), else the config's
camera fields (whose defaults are the Replica camera: 1200 x 680, fx = fy = 600, cx = 599.5,
cy = 339.5). TUM's fr1 / fr2 / fr3 cameras differ and the folder does not say which, so a TUM folder
without a file needs ``--set camera.width=640 ...``; an image of another size than the camera is an
error. Depth scale: ``camera.depth_scale`` when > 0, else the file's, else the layout's.
Images are reduced by ``camera.downsample`` (``downsample_rgb`` / ``downsample_depth``).
"""

from __future__ import annotations

import dataclasses
import json
import re
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from narutojax import geometry
from narutojax.config import CameraConfig

MAX_TIME_DIFF = 0.02  # seconds, TUM associate.py's default
DEPTH_SCALES = {"tum": 5000.0, "replica": 6553.5}  # depth PNG units per metre of each layout
INTRINSICS_FILES = ("camera.yaml", "camera.yml", "intrinsics.json")
_FIELDS = ("fx", "fy", "cx", "cy", "width", "height")
_ALIASES = {"w": "width", "h": "height", "png_depth_scale": "depth_scale", "factor": "depth_scale"}


@dataclass(frozen=True)
class Sequence:
    """A recorded RGB-D sequence of T frames (files are read per frame: ``frame``).

    layout: "tum" or "replica"; root: the folder; rgb_paths, depth_paths: T paths each;
    timestamps: (T,) float64 seconds (Replica: frame numbers); gt_poses: (T, 4, 4) float32
    camera-to-world (narutojax convention) or None; camera: full-resolution intrinsics with the
    config's downsample and range; depth_scale: PNG units per metre; intrinsics_source: the file
    read, or "config camera fields"."""

    layout: str
    root: Path
    rgb_paths: tuple
    depth_paths: tuple
    timestamps: np.ndarray
    gt_poses: np.ndarray | None
    camera: CameraConfig
    depth_scale: float
    intrinsics_source: str

    def __len__(self) -> int:
        return len(self.rgb_paths)

    def frame(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``index`` after ``camera.downsample``: rgb (h, w, 3) float32 in [0, 1], depth (h, w)
        float32 metres (0: no reading, or outside [camera.min_depth, camera.max_depth])."""
        cam = self.camera
        rgb = read_image(self.rgb_paths[index], (cam.height, cam.width), rgb=True)
        raw = read_image(self.depth_paths[index], (cam.height, cam.width), rgb=False)
        depth = raw.astype(np.float32) / np.float32(self.depth_scale)
        depth = np.where((depth < cam.min_depth) | (depth > cam.max_depth), 0.0, depth).astype(np.float32)
        return downsample_rgb(rgb.astype(np.float32) / 255.0, cam.downsample), downsample_depth(depth, cam.downsample)


def read_sequence(path, camera: CameraConfig, max_time_diff: float = MAX_TIME_DIFF) -> Sequence:
    """Read a sequence folder of either layout (see the module docstring). path: the folder;
    camera: the config's camera (intrinsics when the folder has none; downsample, depth range,
    depth_scale). -> Sequence; FileNotFoundError / ValueError name the missing file or field."""
    root = Path(path)
    if not root.is_dir():
        raise FileNotFoundError(f"sequence folder {root} does not exist")
    if (root / "rgb.txt").is_file() or (root / "depth.txt").is_file():
        layout, rgb_paths, depth_paths, stamps, gt = _read_tum(root, max_time_diff)
    elif (root / "results").is_dir():
        layout, rgb_paths, depth_paths, stamps, gt = _read_replica(root)
    else:
        raise FileNotFoundError(f"sequence folder {root}: neither a TUM RGB-D folder ({root / 'rgb.txt'}, {root / 'depth.txt'}) nor NICE-SLAM Replica frames ({root / 'results'}/frame000000.jpg)")
    for file in (*rgb_paths, *depth_paths):
        if not file.is_file():
            raise FileNotFoundError(f"sequence {root}: missing image file {file}")
    camera, source, file_scale = read_intrinsics(root, camera)
    scale = camera.depth_scale if camera.depth_scale > 0 else (file_scale or DEPTH_SCALES[layout])
    return Sequence(layout, root, tuple(rgb_paths), tuple(depth_paths), np.asarray(stamps, np.float64), gt, camera, float(scale), source)


# ----------------------------------------------------------------------------- TUM RGB-D


def read_file_list(path) -> tuple[np.ndarray, list[list[str]]]:
    """A TUM list file: ``timestamp value ...`` lines, ``#`` comments and blank lines skipped.
    -> (timestamps (N,) float64, the values of each line). ValueError names the file and line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sequence file {path} does not exist")
    stamps, values = [], []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.replace(",", " ").split()
        if not parts or parts[0].startswith("#"):
            continue
        try:
            stamps.append(float(parts[0]))
        except ValueError:
            raise ValueError(f"sequence file {path}, line {number}: the first entry is not a timestamp: {line[:60]!r}") from None
        if len(parts) < 2:
            raise ValueError(f"sequence file {path}, line {number}: a timestamp without data")
        values.append(parts[1:])
    if not stamps:
        raise ValueError(f"sequence file {path} lists nothing")
    return np.asarray(stamps, np.float64), values


def associate(first, second, max_difference: float = MAX_TIME_DIFF) -> np.ndarray:
    """Pair two timestamp lists one to one, as TUM's associate.py: all pairs closer than
    ``max_difference`` taken greedily by increasing difference. first: (N,), second: (M,) seconds
    -> (K, 2) int64 index pairs (i into first, j into second), sorted by i."""
    first, second = np.asarray(first, np.float64).ravel(), np.asarray(second, np.float64).ravel()
    by_time = np.argsort(second, kind="stable")  # candidates from a sorted search, not an N x M table
    lo = np.searchsorted(second[by_time], first - max_difference, side="right")
    hi = np.searchsorted(second[by_time], first + max_difference, side="left")
    i = np.repeat(np.arange(len(first)), np.maximum(hi - lo, 0))
    j = by_time[np.concatenate([np.arange(a, b) for a, b in zip(lo, hi)] + [np.zeros(0, np.int64)]).astype(np.int64)]
    diff = np.abs(first[i] - second[j])
    i, j, diff = i[diff < max_difference], j[diff < max_difference], diff[diff < max_difference]
    order = np.lexsort((j, i, diff))  # by difference, ties by index: deterministic
    used_i, used_j, pairs = set(), set(), []
    for a, b in zip(i[order], j[order]):
        if a not in used_i and b not in used_j:
            used_i.add(a)
            used_j.add(b)
            pairs.append((a, b))
    return np.asarray(sorted(pairs), np.int64).reshape(-1, 2)


def tum_pose(row) -> np.ndarray:
    """A TUM pose ``tx ty tz qx qy qz qw`` (7,) -> camera-to-world (4, 4) float64 (the quaternion,
    scalar last as in TUM and scipy, normalised)."""
    from scipy.spatial.transform import Rotation

    row = np.asarray([float(v) for v in row], np.float64)
    if row.shape != (7,) or not np.all(np.isfinite(row)) or np.linalg.norm(row[3:]) < 1e-9:
        raise ValueError(f"TUM pose must be 7 finite numbers with a non-zero quaternion, got {row.tolist()}")
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(row[3:]).as_matrix()
    pose[:3, 3] = row[:3]
    return pose


def _read_tum(root: Path, max_time_diff: float):
    rgb_t, rgb_v = read_file_list(root / "rgb.txt")
    depth_t, depth_v = read_file_list(root / "depth.txt")
    pairs = associate(rgb_t, depth_t, max_time_diff)
    if not len(pairs):
        raise ValueError(f"sequence {root}: no rgb.txt / depth.txt timestamps within {max_time_diff} s of each other")
    gt = None
    if (root / "groundtruth.txt").is_file():
        gt_t, gt_v = read_file_list(root / "groundtruth.txt")
        bad = [n for n, v in enumerate(gt_v) if len(v) != 7]
        if bad:
            raise ValueError(f"sequence file {root / 'groundtruth.txt'}: entry {bad[0] + 1} has {len(gt_v[bad[0]])} values after the timestamp, expected 7 (tx ty tz qx qy qz qw)")
        with_gt = associate(rgb_t[pairs[:, 0]], gt_t, max_time_diff)
        if not len(with_gt):
            raise ValueError(f"sequence {root}: no groundtruth.txt pose within {max_time_diff} s of a frame")
        gt = np.stack([tum_pose([float(v) for v in gt_v[j]]) for j in with_gt[:, 1]]).astype(np.float32)
        pairs = pairs[with_gt[:, 0]]
    rgb = [root / rgb_v[i][0] for i in pairs[:, 0]]
    depth = [root / depth_v[j][0] for j in pairs[:, 1]]
    return "tum", rgb, depth, rgb_t[pairs[:, 0]], gt


# ----------------------------------------------------------------------------- NICE-SLAM Replica


def replica_pose(row) -> np.ndarray:
    """A traj.txt line's 16 numbers (row-major camera-to-world, OpenCV axes) -> (4, 4) float64."""
    pose = np.asarray([float(v) for v in row], np.float64)
    if pose.shape != (16,) or not np.all(np.isfinite(pose)):
        raise ValueError(f"a pose must be 16 finite numbers, got {pose.size}: {pose.tolist()[:16]}")
    pose = pose.reshape(4, 4)
    if not np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0), atol=1e-6):
        raise ValueError(f"a pose's last row must be 0 0 0 1, got {pose[3].tolist()}")
    return pose


def _read_replica(root: Path):
    results = root / "results"
    numbers = sorted(int(m.group(1)) for p in results.iterdir() if (m := re.fullmatch(r"frame(\d+)\.jpg", p.name)))
    if not numbers:
        raise FileNotFoundError(f"sequence {root}: no colour frames {results}/frame%06d.jpg")
    rgb = [results / f"frame{n:06d}.jpg" for n in numbers]
    depth = [results / f"depth{n:06d}.png" for n in numbers]
    gt = None
    traj = root / "traj.txt"
    if traj.is_file():
        rows = [line.split() for line in traj.read_text().splitlines() if line.strip() and not line.lstrip().startswith("#")]
        if len(rows) <= numbers[-1]:
            raise ValueError(f"sequence file {traj} holds {len(rows)} poses, but the frames go up to number {numbers[-1]}")
        try:
            gt = np.stack([replica_pose(rows[n]) for n in numbers]).astype(np.float32)
        except ValueError as err:
            raise ValueError(f"sequence file {traj}: {err}") from None
    return "replica", rgb, depth, np.asarray(numbers, np.float64), gt


# ----------------------------------------------------------------------------- intrinsics and images


def read_intrinsics(root, camera: CameraConfig) -> tuple[CameraConfig, str, float | None]:
    """The sequence camera: ``camera`` with fx, fy, cx, cy, width, height from DIR's intrinsics file
    (``INTRINSICS_FILES``, the first present) or unchanged. -> (camera, source, the file's
    depth_scale or None); ValueError names the file and the missing field."""
    root = Path(root)
    found = [root / name for name in INTRINSICS_FILES if (root / name).is_file()]
    if not found:
        return camera, "config camera fields", None
    path = found[0]
    try:
        if path.suffix == ".json":
            data = json.loads(path.read_text())
        else:
            import yaml

            data = yaml.safe_load(path.read_text())
    except Exception as err:  # a parse error of either format
        raise ValueError(f"intrinsics file {path} cannot be read: {err}") from None
    if not isinstance(data, dict):
        raise ValueError(f"intrinsics file {path} must hold a mapping of fields, got {type(data).__name__}")
    for section in ("camera", "cam"):
        if isinstance(data.get(section), dict):
            data = data[section]
    data = {_ALIASES.get(str(k).lower(), str(k).lower()): v for k, v in data.items()}
    missing = [k for k in _FIELDS if k not in data]
    if missing:
        raise ValueError(f"intrinsics file {path} has no field {missing[0]} (needs {', '.join(_FIELDS)}; depth_scale optional)")
    try:
        fields = {k: float(data[k]) for k in _FIELDS}
        scale = float(data["depth_scale"]) if data.get("depth_scale") is not None else None
    except (TypeError, ValueError) as err:
        raise ValueError(f"intrinsics file {path}: a field is not a number: {err}") from None
    for k in ("width", "height"):
        if fields[k] != int(fields[k]) or fields[k] < 1:
            raise ValueError(f"intrinsics file {path}: field {k} must be a positive integer, got {data[k]!r}")
    fields["width"], fields["height"] = int(fields["width"]), int(fields["height"])
    return dataclasses.replace(camera, **fields), str(path), scale


def read_image(path, shape: tuple[int, int], rgb: bool) -> np.ndarray:
    """An image file as read: rgb -> (H, W, 3) uint8; depth -> (H, W) uint16 (16-bit PNG).
    shape: the camera's (height, width) at full resolution; another size is a ValueError."""
    from PIL import Image

    with Image.open(path) as image:
        if rgb:
            data = np.asarray(image.convert("RGB"), np.uint8)
        else:
            data = np.asarray(image)
            if data.ndim != 2 or data.dtype.kind not in "ui" or data.min(initial=0) < 0 or data.max(initial=0) > 65535:
                raise ValueError(f"depth image {path} is not a one-channel 16-bit image (mode {image.mode})")
            data = data.astype(np.uint16)
    if data.shape[:2] != tuple(shape):
        raise ValueError(
            f"image {path} is {data.shape[1]} x {data.shape[0]}, but the camera is {shape[1]} x {shape[0]} "
            f"(give the folder a camera.yaml / intrinsics.json, or --set camera.width=... camera.height=... camera.fx=...)"
        )
    return data


def downsample_rgb(rgb: np.ndarray, factor: int) -> np.ndarray:
    """Mean of each factor x factor block (the image cropped to whole blocks), so downsampled pixel
    centres sit where ``CameraConfig.intrinsics`` puts them. (H, W, 3) -> (H // f, W // f, 3)."""
    if factor == 1:
        return rgb
    h, w = rgb.shape[0] // factor, rgb.shape[1] // factor
    blocks = rgb[: h * factor, : w * factor].reshape(h, factor, w, factor, 3)
    return blocks.mean(axis=(1, 3), dtype=np.float32)


def downsample_depth(depth: np.ndarray, factor: int) -> np.ndarray:
    """The pixel at offset (f - 1) // 2 of each block (nearest, never a mix across depth edges or
    with invalid 0; the block centre exactly for odd factors). (H, W) -> (H // f, W // f)."""
    if factor == 1:
        return depth
    h, w = depth.shape[0] // factor, depth.shape[1] // factor
    offset = (factor - 1) // 2
    return np.ascontiguousarray(depth[offset : h * factor : factor, offset : w * factor : factor][:h, :w])


# ----------------------------------------------------------------------------- mapping helpers


def sequence_bound(sequence: Sequence, poses: np.ndarray, margin: float, max_frames: int = 50, stride: int = 2) -> np.ndarray:
    """A mapping bound from the depth back-projected at ``poses`` (T, 4, 4) (GT poses, or the first
    pose for every frame): the box of the points of up to ``max_frames`` evenly spaced frames (every
    ``stride``-th pixel) and the camera centres, grown by ``margin`` metres. -> (3, 2) float32."""
    cam = sequence.camera
    dirs = np.asarray(geometry.pixel_directions(geometry.image_pixels(cam.image_width, cam.image_height), cam.intrinsics))
    dirs = dirs.reshape(cam.image_height, cam.image_width, 3)[::stride, ::stride].reshape(-1, 3)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for t in np.unique(np.linspace(0, len(poses) - 1, min(len(poses), max_frames)).round().astype(int)):
        depth = sequence.frame(int(t))[1][::stride, ::stride].reshape(-1)
        pose = np.asarray(poses[t], np.float64)
        points = np.concatenate([(dirs[depth > 0] * depth[depth > 0, None]) @ pose[:3, :3].T + pose[:3, 3], pose[None, :3, 3]])
        lo, hi = np.minimum(lo, points.min(axis=0)), np.maximum(hi, points.max(axis=0))
    return np.stack([lo - margin, hi + margin], axis=1).astype(np.float32)


class SequenceSimulator:
    """A recorded sequence as the loop's simulator (``sim.simulator.RecordedSimulator``): step t of the
    loop observes frame t - 1 (the start frame 0), whatever the pose (the recording is the world); no
    move is refused. bound: (3, 2) the mapping bound; camera: the run's ``CameraConfig`` (the
    sequence's, with its depth scale). ``frames``: the same frames as a host frame source by loop
    step (``run_parts.frame_source``); ``seconds``: the host time of each cast ("sim")."""

    recorded = True

    def __init__(self, sequence: Sequence, bound, camera: CameraConfig):
        self.sequence = sequence
        self.bound = np.asarray(bound, np.float32)
        self.camera = camera
        self.seconds: dict = {"sim": [], "gt_collision": []}
        self.frames = _FramesByStep(self)
        self._cached: tuple[int, tuple] | None = None

    def frame_pixels(self, index: int, pixel_index) -> tuple[np.ndarray, np.ndarray]:
        """Recorded pixels of frame ``index``. pixel_index: (P,) row-major into the downsampled image ->
        rgb (P, 3) float32, depth (P,) float32 (0: no reading; a recording tells no miss from a dropout)."""
        if not 0 <= index < len(self.sequence):
            raise IndexError(f"{self.sequence.root}: frame {index} asked of a sequence of {len(self.sequence)} frames")
        if self._cached is None or self._cached[0] != index:
            rgb, depth = self.sequence.frame(index)
            self._cached = (index, (rgb.reshape(-1, 3), depth.reshape(-1)))
        rgb, depth = self._cached[1]
        index_ = np.asarray(pixel_index).ravel()
        return rgb[index_], depth[index_]

    def observe(self, pose, pixel_index, key, frame_index: int = 0):
        """Frame ``frame_index``'s pixels (pose and key are not used). -> rgb (P, 3), depth (P,) float32."""
        start = time.perf_counter()
        out = self.frame_pixels(int(frame_index), pixel_index)
        self.seconds["sim"].append(time.perf_counter() - start)
        return out

    def move_free(self, p0, p1):
        """Every move is free: the recording went there."""
        return np.bool_(True)


class _FramesByStep:
    """A ``SequenceSimulator``'s frames as a host frame source indexed by loop step (``pixels(t, ...)``:
    frame max(t - 1, 0), the frame step t observed; c2w, noise_seed and miss_depth are not used)."""

    def __init__(self, simulator: SequenceSimulator):
        self.simulator = simulator

    def pixels(self, t: int, c2w, pixel_index, noise_seed=None, miss_depth: float = 0.0):
        return self.simulator.frame_pixels(max(int(t) - 1, 0), pixel_index)
