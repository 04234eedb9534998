"""Pictures of objects resting on the table (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from stableplace.objects.rigid import RigidObject  # noqa: E402

_LIGHT = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])


def render_placement(obj: RigidObject, rotation: np.ndarray, position: np.ndarray,
                     path: Path, title: str = "", size_px: int = 360) -> Path:
    """Render the object at a pose above a patch of the table to a PNG file."""
    vertices = obj.mesh.vertices @ np.asarray(rotation).T + np.asarray(position)
    faces = obj.mesh.faces
    triangles = vertices[faces]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-15)
    shade = 0.35 + 0.65 * np.clip(normals @ _LIGHT, 0.0, 1.0)
    colours = np.outer(shade, [0.55, 0.62, 0.75])

    fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    # Draw in insertion order: table first, object over it (depth sorting across the two
    # collections puts the table in front of the part).
    ax = fig.add_subplot(projection="3d", computed_zorder=False)
    centre = vertices.mean(axis=0)
    half = 0.6 * np.ptp(vertices, axis=0).max()
    table = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half * 1.1 + centre[:2]
    ax.add_collection3d(Poly3DCollection([np.c_[table, np.zeros(4)]], zorder=0,
                                         facecolor=(0.85, 0.78, 0.65), edgecolor="none"))
    ax.add_collection3d(Poly3DCollection(triangles, facecolors=colours, edgecolor="none",
                                         zorder=1))
    return _finish(fig, ax, centre, half, centre[2] - half, 22, title, path)


def _finish(fig, ax, centre, half, z_low, elevation, title, path) -> Path:
    """Frame a cube of side 2·half around ``centre`` (from ``z_low`` up) and save the PNG."""
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(z_low, z_low + 2 * half)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elevation, azim=-60)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    fig.subplots_adjust(0, 0, 1, 0.93)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def render_cloud(points: np.ndarray, path: Path, title: str = "", size_px: int = 360,
                 max_points: int = 4000) -> Path:
    """Scatter a world-frame point cloud (coloured by height) over the table to a PNG file."""
    points = np.asarray(points)
    if len(points) > max_points:   # evenly thinned: the picture, not the data
        points = points[np.linspace(0, len(points) - 1, max_points).astype(int)]
    fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
    ax = fig.add_subplot(projection="3d")
    ax.scatter(points[:, 0], points[:, 1], points[:, 2], c=points[:, 2], s=1.5,
               cmap="viridis", depthshade=False)
    centre = points.mean(axis=0)
    half = 0.6 * np.ptp(points, axis=0).max()
    return _finish(fig, ax, centre, half, max(0.0, centre[2] - half), 28, title, path)
