"""Figures people look at: depth frames, clouds coloured by label or confidence, grasps as gripper wireframes.

Matplotlib with the Agg backend only (no screen needed).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .atomic import atomic_path, check_figure_path  # noqa: E402
from .geometry import PANDA_DEPTH, transform_points  # noqa: E402


def gripper_wireframe(T_frame_grasp: np.ndarray, width: np.ndarray | float) -> np.ndarray:
    """Line segments ``(M, 4, 2, 3)`` drawing each grasp ``(M, 4, 4)`` as the usual Panda "fork" in its frame."""
    T = np.asarray(T_frame_grasp).reshape(-1, 4, 4)
    w = np.broadcast_to(np.asarray(width, dtype=float), (len(T),))
    bar = 0.066
    segs = np.zeros((len(T), 4, 2, 3))
    segs[:, 0] = [[0, 0, 0], [0, 0, bar]]
    segs[:, 1, 0] = np.stack([-w / 2, 0 * w, 0 * w + bar], -1)
    segs[:, 1, 1] = np.stack([w / 2, 0 * w, 0 * w + bar], -1)
    for k, sign in ((2, -1), (3, 1)):
        segs[:, k, 0] = np.stack([sign * w / 2, 0 * w, 0 * w + bar], -1)
        segs[:, k, 1] = np.stack([sign * w / 2, 0 * w, 0 * w + PANDA_DEPTH], -1)
    flat = segs.reshape(len(T), -1, 3)
    return transform_points(T, flat).reshape(len(T), 4, 2, 3)


def draw_grasps(ax, T_frame_grasp: np.ndarray, width, colors) -> None:
    """Draw grasps on a 3-D axis; ``colors`` is one colour or one per grasp."""
    segs = gripper_wireframe(T_frame_grasp, width)
    colors = [colors] * len(segs) if isinstance(colors, str) or np.ndim(colors) == 1 else colors
    for grasp, c in zip(segs, colors, strict=False):
        for a, b in grasp:
            ax.plot(*zip(a, b, strict=True), color=c, linewidth=1.0)


def set_equal_3d(ax, points: np.ndarray) -> None:
    lo, hi = points.min(0), points.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2 + 1e-3
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)


def plot_cloud_with_grasps(ax, points: np.ndarray, values: np.ndarray, grasps: np.ndarray, widths: np.ndarray,
                           grasp_colors, title: str, cmap: str = "viridis", max_points: int = 15000) -> None:
    """Scatter ``points (N, 3)`` coloured by ``values (N,)`` and overlay grasp wireframes."""
    rng = np.random.default_rng(0)
    keep = rng.choice(len(points), size=min(max_points, len(points)), replace=False) if len(points) else []
    p = points[keep]
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], c=np.asarray(values)[keep], s=0.5, cmap=cmap, vmin=0, vmax=1)
    if len(grasps):
        draw_grasps(ax, grasps, widths, grasp_colors)
    if len(p):
        set_equal_3d(ax, p)
    ax.set_title(title)
    ax.set_axis_off()


def save_figure(fig, path: Path) -> Path:
    """Save under a temp name, then rename, so a half-written figure never has the final name; the format is the
    suffix's (``check_figure_path``)."""
    path = check_figure_path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def depth_grid_with_3d(depth_frames: np.ndarray):
    """A figure with the depth frames in a grid on the left and a 3-D axis on the right; returns both (no frames,
    as a point-cloud clip has: the 3-D axis alone)."""
    n = len(depth_frames)
    if n == 0:
        fig = plt.figure(figsize=(9, 8.4))
        return fig, fig.add_subplot(projection="3d")
    cols = int(np.ceil(np.sqrt(n)))
    rows = int(np.ceil(n / cols))
    fig = plt.figure(figsize=(4.5 * cols + 9, 4.2 * max(rows, 2)))
    grid = fig.add_gridspec(max(rows, 2), cols + 2)
    for i, d in enumerate(depth_frames):
        ax = fig.add_subplot(grid[i // cols, i % cols])
        d = np.asarray(d, dtype=float)
        ax.imshow(np.where(d > 0, d, np.nan), cmap="magma")
        ax.set_title(f"depth frame {i - n + 1} (dark = near)" if i < n - 1 else "newest depth frame (dark = near)")
        ax.set_axis_off()
    return fig, fig.add_subplot(grid[:, cols:], projection="3d")


def plot_example(example: dict, path: Path, max_grasps: int = 60, title: str = "") -> Path:
    """Preview of one data-set example: depth frames, the fused cloud coloured by label, GT grasps."""
    fig, ax = depth_grid_with_3d(example["depth"])
    # the scene is drawn in the world frame (z up), cropped to where the grasps are, so objects fill the view
    T_world_latest = example["T_world_latest"]
    pts = transform_points(T_world_latest, example["points"].reshape(-1, 3))
    lab = example["labels"].reshape(-1).astype(float)
    g = T_world_latest @ example["grasps"]
    contacts = transform_points(T_world_latest, example["contacts"].reshape(-1, 3))
    if len(contacts):
        lo, hi = contacts.min(0) - 0.08, contacts.max(0) + 0.08
        inside = ((pts >= lo) & (pts <= hi)).all(1)
        pts, lab = pts[inside], lab[inside]
    rng = np.random.default_rng(0)
    pick = rng.choice(len(g), size=min(max_grasps, len(g)), replace=False) if len(g) else np.zeros(0, int)
    widths = np.linalg.norm(example["contacts"][:, 1] - example["contacts"][:, 0], axis=-1)
    plot_cloud_with_grasps(ax, pts, lab, g[pick], widths[pick], "tab:green",
                           title or f"{len(g)} GT grasps, {int(lab.sum())} positive points", cmap="coolwarm")
    ax.view_init(elev=40, azim=-60)
    return save_figure(fig, path)


def around_grasps(points: np.ndarray, centres: np.ndarray, margin: float = 0.2) -> np.ndarray:
    """``(N,)`` bool: the points ``(N, 3)`` inside the horizontal box spanned by the grasp ``centres (K, 3)``
    widened by ``margin`` metres, so the figure shows the scene around every drawn grasp and not the far floor
    (a box around the grasps' median left grasps on a distant object floating without their points)."""
    lo, hi = centres[:, :2].min(0) - margin, centres[:, :2].max(0) + margin
    return ((points[:, :2] >= lo) & (points[:, :2] <= hi)).all(1)


def plot_detections(depth_frames: np.ndarray, points_cam: np.ndarray, conf: np.ndarray, poses_cam: np.ndarray,
                    widths: np.ndarray, path: Path, T_world_cam: np.ndarray | None = None, title: str = "",
                    max_grasps: int = 40) -> Path:
    """Streaming result figure: the window's depth frames, the newest cloud coloured by confidence and the most
    confident grasps as gripper wireframes, drawn in the world frame (z up) when ``T_world_cam`` is given."""
    fig, ax = depth_grid_with_3d(depth_frames)
    T = np.eye(4) if T_world_cam is None else np.asarray(T_world_cam, dtype=float)
    pts = transform_points(T, np.asarray(points_cam, dtype=float))
    poses = T @ np.asarray(poses_cam, dtype=float)
    k = min(max_grasps, len(poses))
    if k:
        near = around_grasps(pts, poses[:k, :3, 3])
        pts, conf = pts[near], np.asarray(conf)[near]
    colors = plt.cm.autumn(np.linspace(0, 0.8, max(k, 1)))[:k]
    plot_cloud_with_grasps(ax, pts, conf, poses[:k], widths[:k], colors, title or f"top {k} grasps")
    ax.view_init(elev=35, azim=-60)
    return save_figure(fig, path)


def rerun_frame_logger(path: Path):
    """A ``log(i, depth, grasps)`` that records each streamed frame (depth in metres, the newest frame's points
    coloured by confidence, the grasps as wireframes) into the rerun file ``path``. Needs the ``viz`` extra."""
    try:
        import rerun as rr
    except ImportError as err:
        raise ValueError("--viz rerun needs the optional extra: pip install 'tsgrasp[viz]' (rerun-sdk)") from err
    rr.init("tsgrasp-demo")
    rr.save(str(path))

    def log_frame(i: int, depth: np.ndarray, res) -> None:
        rr.set_time("frame", sequence=i)
        rr.log("camera/depth", rr.DepthImage(depth, meter=1.0))
        if res.all_points_cam is not None:
            c = res.all_confidences
            colors = (np.stack([c, 1 - c, 0 * c], 1) * 255).astype(np.uint8)
            rr.log("camera/points", rr.Points3D(res.all_points_cam, colors=colors, radii=0.002))
        strips = gripper_wireframe(res.poses_cam, res.widths).reshape(-1, 2, 3) if len(res) else np.zeros((0, 2, 3))
        rr.log("camera/grasps", rr.LineStrips3D(strips, colors=[255, 140, 0]))

    return log_frame
