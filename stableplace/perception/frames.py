"""Depth frames of a camera rig: the pinhole model and the camera folder format.

A camera folder holds ``camera.json`` and one depth image (and optionally one colour
image) per frame::

    camera.json    {"width": W, "height": H, "fx": .., "fy": .., "cx": .., "cy": ..,
                    "depth_scale": 0.001,
                    "frames": [{"depth": "depth_000.png", "color": "color_000.png",
                                "camera_to_world": [[4 × 4, row-major]]}, ...]}
    depth_000.png  16-bit PNG: depth along the optical axis × depth_scale = metres,
                   0 = no reading (or a float32 .npy in metres)
    color_000.png  8-bit RGB PNG, optional

Cameras follow OpenCV (x right, y down, z forward) and the plain pinhole model: pixel
(u, v), column u and row v, with its centre at image coordinates (u, v), sees the ray
through camera point ((u − cx)/fx, (v − cy)/fy, 1). ``camera_to_world`` maps camera
coordinates to the world frame the robot uses (any frame: the table need not be z = 0).
A frame's own ``width``, ``height``, ``fx``, ``fy``, ``cx`` or ``cy`` override the
top-level values.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from stableplace.errors import StableplaceError
from stableplace.geometry.pose import Pose
from stableplace.io import atomic_path, write_json_atomic

CAMERA_FILE = "camera.json"
INTRINSIC_KEYS = ("width", "height", "fx", "fy", "cx", "cy")
#: A camera_to_world whose rotation is further than this from orthonormal is not rigid.
_RIGID_TOLERANCE = 1e-4


@dataclass(frozen=True)
class PinholeIntrinsics:
    """Image size in pixels and the pinhole parameters in pixels (OpenCV's K)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def to_dict(self) -> dict:
        return {"width": int(self.width), "height": int(self.height), "fx": float(self.fx),
                "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy)}


@dataclass(frozen=True, eq=False)
class DepthFrame:
    """One depth image and where its camera was.

    Attributes:
        depth: (H, W) float64 depth along the optical axis in metres; 0 = no reading.
        intrinsics: the camera's :class:`PinholeIntrinsics` (W × H).
        camera_to_world: camera (OpenCV axes) → world.
        color: (H, W, 3) uint8 RGB image, or None.
    """

    depth: np.ndarray
    intrinsics: PinholeIntrinsics
    camera_to_world: Pose
    color: np.ndarray | None = None

    def __post_init__(self) -> None:
        # Shapes are checked here once (read_frames has already reported a user's bad file
        # in words; a mismatch here is a bug of the caller).
        depth = np.array(self.depth, dtype=np.float64)
        size = (self.intrinsics.height, self.intrinsics.width)
        if depth.shape != size:
            raise ValueError(f"depth has shape {depth.shape}, the intrinsics say {size}")
        object.__setattr__(self, "depth", depth)
        if self.color is not None:
            color = np.asarray(self.color)
            if color.shape != (*size, 3) or color.dtype != np.uint8:
                raise ValueError(f"color must be a {size + (3,)} uint8 array, got "
                                 f"{color.dtype} {color.shape}")

    def world_points(self, mask: np.ndarray | None = None) -> np.ndarray:
        """World points (M, 3) of the pixels in ``mask`` (default: every finite reading
        > 0)."""
        if mask is None:
            mask = np.isfinite(self.depth) & (self.depth > 0)
        return self.camera_to_world.apply(back_project(self.depth, self.intrinsics, mask))


def pixel_rays(intrinsics: PinholeIntrinsics) -> np.ndarray:
    """(H, W, 3) camera-frame ray of every pixel, scaled to z = 1: pixel (u, v) at row v,
    column u sees ``((u − cx)/fx, (v − cy)/fy, 1)``; times a depth it is the point seen."""
    v, u = np.indices((intrinsics.height, intrinsics.width), dtype=np.float64)
    return np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                     np.ones_like(u)], axis=2)


def back_project(depth: np.ndarray, intrinsics: PinholeIntrinsics,
                 mask: np.ndarray) -> np.ndarray:
    """Camera-frame points (M, 3) of the pixels where ``mask`` (H, W) is true, in row-major
    order; ``depth`` (H, W) is along the optical axis (z), in metres."""
    return pixel_rays(intrinsics)[mask] * depth[mask][:, None]


def _back_project_naive(depth: np.ndarray, intrinsics: PinholeIntrinsics,
                        mask: np.ndarray) -> np.ndarray:
    """Slow reference for :func:`back_project`: one pixel at a time, by the ray's scale."""
    points = []
    for v in range(depth.shape[0]):
        for u in range(depth.shape[1]):
            if mask[v, u]:
                ray = np.array([(u - intrinsics.cx) / intrinsics.fx,
                                (v - intrinsics.cy) / intrinsics.fy, 1.0])
                points.append(ray * depth[v, u])
    return np.array(points).reshape(-1, 3)


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Pixels (H, W bool) next to a depth discontinuity: a 4-neighbour's depth differs by
    more than ``jump`` × the nearer of the two. Pixels without a reading (0) never count
    as a neighbour, so the border of a hole is not an edge."""
    edge = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        a = np.moveaxis(depth, axis, 0)
        near, far = np.minimum(a[1:], a[:-1]), np.maximum(a[1:], a[:-1])
        step = (near > 0) & (far - near > jump * near)
        marked = np.moveaxis(edge, axis, 0)   # a view: writes go into edge
        marked[1:] |= step
        marked[:-1] |= step
    return edge


# -- reading --------------------------------------------------------------------------------
def read_frames(folder) -> list[DepthFrame]:
    """Read a camera folder (see the module docstring).

    Raises:
        StableplaceError: one line naming the file, for a missing folder or camera.json,
            JSON that does not parse, a missing or mistyped key, a missing or unreadable
            image, an image of the wrong size or type (8-bit depth, grey colour), or a
            camera_to_world that is not a rigid 4 × 4 transform.
    """
    folder = Path(folder)
    path = folder / CAMERA_FILE
    if not folder.is_dir():
        problem = "is not a folder" if folder.exists() else "no such folder"
        raise StableplaceError(f"{folder}: {problem} (a camera folder holds {CAMERA_FILE} "
                               "and depth images)")
    if not path.is_file():
        raise StableplaceError(f"{path}: no such file (a camera folder needs one)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StableplaceError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise StableplaceError(f"{path}: expected a JSON object")
    frames = data.get("frames")
    if not isinstance(frames, list) or not frames:
        raise StableplaceError(f"{path}: needs a non-empty list 'frames'")
    return [_read_frame(folder, path, data, entry, index) for index, entry in
            enumerate(frames)]


def _read_frame(folder: Path, path: Path, top: dict, entry, index: int) -> DepthFrame:
    where = f"{path}: frame {index}"
    if not isinstance(entry, dict):
        raise StableplaceError(f"{where}: expected a JSON object")
    intrinsics = _intrinsics({**top, **entry}, where)
    camera_to_world = _rigid(entry.get("camera_to_world"), where)
    depth_name = _string(entry, "depth", where)
    if depth_name.lower().endswith(".npy"):
        depth = _read_npy_depth(folder / depth_name, intrinsics)
    else:
        scale = _number({**top, **entry}, "depth_scale", where)
        if scale <= 0:
            raise StableplaceError(f"{where}: depth_scale must be positive, got {scale}")
        depth = _read_png(folder / depth_name, intrinsics, ("I;16", "I;16B", "I"),
                          "a 16-bit depth PNG").astype(np.float64) * scale
    color = None
    if entry.get("color") is not None:
        color = _read_png(folder / _string(entry, "color", where), intrinsics, ("RGB",),
                          "an 8-bit RGB PNG")
    return DepthFrame(depth, intrinsics, camera_to_world, color)


def _intrinsics(values: dict, where: str) -> PinholeIntrinsics:
    numbers = {key: _number(values, key, where) for key in INTRINSIC_KEYS}
    for key in ("width", "height"):
        if numbers[key] != int(numbers[key]) or numbers[key] < 1:
            raise StableplaceError(f"{where}: {key} must be a positive integer, got "
                                   f"{numbers[key]}")
        numbers[key] = int(numbers[key])
    if numbers["fx"] <= 0 or numbers["fy"] <= 0:
        raise StableplaceError(f"{where}: fx and fy must be positive")
    return PinholeIntrinsics(**numbers)


def _number(values: dict, key: str, where: str) -> float:
    if key not in values:
        raise StableplaceError(f"{where}: missing key {key!r}")
    value = values[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise StableplaceError(f"{where}: {key} must be a number, got {value!r}")
    return float(value)


def _string(values: dict, key: str, where: str) -> str:
    if key not in values:
        raise StableplaceError(f"{where}: missing key {key!r}")
    if not isinstance(values[key], str) or not values[key]:
        raise StableplaceError(f"{where}: {key} must be a file name, got {values[key]!r}")
    return values[key]


def _rigid(matrix, where: str) -> Pose:
    if matrix is None:
        raise StableplaceError(f"{where}: missing key 'camera_to_world'")
    try:
        matrix = np.array(matrix, dtype=np.float64)
    except (TypeError, ValueError):
        raise StableplaceError(f"{where}: camera_to_world must be a 4 × 4 matrix of "
                               "numbers") from None
    if matrix.shape != (4, 4) or not np.isfinite(matrix).all():
        raise StableplaceError(f"{where}: camera_to_world must be a 4 × 4 matrix of finite "
                               f"numbers, got shape {matrix.shape}")
    rotation = matrix[:3, :3]
    if (not np.allclose(rotation.T @ rotation, np.eye(3), atol=_RIGID_TOLERANCE)
            or np.linalg.det(rotation) < 0 or not np.allclose(matrix[3], [0, 0, 0, 1])):
        raise StableplaceError(f"{where}: camera_to_world is not a rigid transform (its "
                               "rotation must be orthonormal with determinant +1, its last "
                               "row 0 0 0 1; metres, no scale)")
    return Pose.from_matrix(matrix)


def _read_png(path: Path, intrinsics: PinholeIntrinsics, modes: tuple[str, ...],
              what: str) -> np.ndarray:
    if not path.is_file():
        raise StableplaceError(f"{path}: no such image")
    try:
        with Image.open(path) as image:
            image.load()
            mode, size = image.mode, image.size
            array = np.asarray(image)
    except (OSError, SyntaxError, ValueError) as exc:   # PIL's errors for broken files
        raise StableplaceError(f"{path}: not a readable image ({exc})") from None
    if mode not in modes:
        raise StableplaceError(f"{path}: is an image of mode {mode}, expected {what}")
    _check_size(path, size, intrinsics)
    if mode == "I" and (array.min() < 0 or array.max() > 65535):
        raise StableplaceError(f"{path}: values outside 0–65535, expected {what}")
    return array


def _read_npy_depth(path: Path, intrinsics: PinholeIntrinsics) -> np.ndarray:
    if not path.is_file():
        raise StableplaceError(f"{path}: no such image")
    try:
        array = np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise StableplaceError(f"{path}: not a readable .npy file ({exc})") from None
    if array.ndim != 2 or array.dtype.kind != "f":
        raise StableplaceError(f"{path}: expected a 2-D float array of depths in metres, got "
                               f"{array.dtype} of shape {array.shape}")
    _check_size(path, (array.shape[1], array.shape[0]), intrinsics)
    depth = array.astype(np.float64)
    # NaN/inf and negative depths are "no reading", as 0 is.
    depth[~np.isfinite(depth) | (depth < 0)] = 0.0
    return depth


def _check_size(path: Path, size: tuple[int, int], intrinsics: PinholeIntrinsics) -> None:
    if size != (intrinsics.width, intrinsics.height):
        raise StableplaceError(f"{path}: is {size[0]} × {size[1]} pixels, camera.json says "
                               f"{intrinsics.width} × {intrinsics.height}")


# -- writing --------------------------------------------------------------------------------
def write_frames(folder, frames: list[DepthFrame], depth_scale: float = 0.001,
                 depth_format: str = "png") -> None:
    """Write ``frames`` as a camera folder that :func:`read_frames` reads back.

    ``depth_format`` ``"png"``: 16-bit PNGs in units of ``depth_scale`` metres (depths are
    rounded to it; beyond 65535 units they become 0, no reading); ``"npy"``: float32
    metres. A camera.json already there is removed first, the images are written next
    and the new camera.json last, each atomically, so a killed write never leaves a
    camera.json that names missing images or images of another capture. Intrinsics shared
    by every frame go to the top level, the others into each frame.
    """
    if depth_format not in ("png", "npy"):
        raise ValueError(f"depth_format must be 'png' or 'npy', got {depth_format!r}")
    if not depth_scale > 0:
        raise ValueError(f"depth_scale must be positive, got {depth_scale}")
    if not frames:
        raise ValueError("no frames to write")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / CAMERA_FILE).unlink(missing_ok=True)
    shared = frames[0].intrinsics.to_dict()
    for frame in frames[1:]:
        own = frame.intrinsics.to_dict()
        shared = {key: value for key, value in shared.items() if own[key] == value}
    entries = []
    for index, frame in enumerate(frames):
        entry = {key: value for key, value in frame.intrinsics.to_dict().items()
                 if key not in shared}
        entry["depth"] = f"depth_{index:03d}.{depth_format}"
        _write_depth(folder / entry["depth"], frame.depth, depth_scale, depth_format)
        if frame.color is not None:
            entry["color"] = f"color_{index:03d}.png"
            with atomic_path(folder / entry["color"]) as temporary:
                Image.fromarray(np.asarray(frame.color, dtype=np.uint8), "RGB").save(
                    temporary, format="PNG")
        entry["camera_to_world"] = np.round(frame.camera_to_world.matrix, 12).tolist()
        entries.append(entry)
    write_json_atomic(folder / CAMERA_FILE, {**shared, "depth_scale": depth_scale,
                                            "frames": entries})


def _write_depth(path: Path, depth: np.ndarray, depth_scale: float, depth_format: str) -> None:
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0)
    with atomic_path(path) as temporary:
        if depth_format == "npy":
            with open(temporary, "wb") as stream:
                np.save(stream, depth.astype(np.float32))
            return
        units = np.round(depth / depth_scale)
        units[units > 65535] = 0
        Image.fromarray(units.astype(np.uint16)).save(temporary, format="PNG")

