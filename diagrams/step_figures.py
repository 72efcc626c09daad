"""The per-decision step figure (paper 000, Fig. 4): one PNG row of five panels drawn from a
DecisionSnapshot after the simulation (matplotlib, Agg backend):

    1 camera view
    2 segmentation with the target estimate T_e (yellow)
    3 the best bounding box to uncover, *BBox (teal); for nbo-task also the ranked candidate
      grasps' contact points (task-suitable green, the others red, the first ranked largest)
      and the task grasp chosen (white star, its approach as a line)
    4 the points TOPADJACENTREGION compared (green)
    5 the region selected (blue) with the chosen grasp's box

Everything is drawn in the camera image: points and boxes in W are projected with the
snapshot's camera pose X_WC (C: camera, Drake convention +z optical axis, +x right, +y down)
and intrinsics (fx, fy, cx, cy) (systems.camera.project).
"""

from dataclasses import dataclass, field

import numpy as np

from pile_retrieval.systems.camera import project

TEAL = (0.0, 0.65, 0.65)
YELLOW = (1.0, 0.9, 0.0)
GREEN = (0.1, 0.9, 0.2)
BLUE = (0.1, 0.3, 1.0)


@dataclass
class DecisionSnapshot:
    """What one decision saw (diagrams/recording.py captures it when the supervisor is about to
    decide; the figures are drawn after the simulation from it)."""

    # Simulated time of the decision, s.
    t: float = 0.0
    # Camera image (H, W, 3) uint8 and the camera model: pose X_WC (4x4) and (fx, fy, cx, cy).
    rgb: np.ndarray | None = None
    X_WC: np.ndarray | None = None
    intrinsics: tuple = (0.0, 0.0, 0.0, 0.0)
    # (H, W) int32 region indices (-1 background) and each region's name, or None (scripted).
    region_image: np.ndarray | None = None
    region_names: list = field(default_factory=list)
    target_index: int | None = None
    # T_e: outline (or points) in W, (M, 3); empty when not estimated.
    target_estimate_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # *BBox and the chosen grasp's box: (4, 3) corners in W, or None.
    best_bbox_W: np.ndarray | None = None
    grasp_box_W: np.ndarray | None = None
    # TOPADJACENTREGION's compared points of the pairs drawn, (N, 3) in W.
    compared_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Mask (H, W) of the selected region (or of the chosen bag, scripted planner).
    selected_mask: np.ndarray | None = None
    # nbo-task: the ranked candidates' contact points in W (most suitable first), which are
    # task-suitable, and the chosen task grasp's contact point and approach (unit, W).
    task_points_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    task_suitable: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    task_star: tuple | None = None
    # T_e drawn as points (an object's posed mesh) instead of an outline.
    estimate_as_points: bool = False
    # Title lines.
    title: str = ""


def crop_box(snap, margin: int = 40, area_W=None) -> tuple:
    """(r0, r1, c0, c1) of the image: the projection of the table area area_W = ((x0, x1),
    (y0, y1)) in W at z = 0 when given (the same crop for every step), else the pixels holding
    regions (or the selected mask) with a margin."""
    h, w = snap.rgb.shape[:2]
    if area_W is not None:
        (x0, x1), (y0, y1) = area_W
        uv = project(
            np.array([[x0, y0, 0], [x0, y1, 0], [x1, y0, 0], [x1, y1, 0]]),
            snap.X_WC,
            *snap.intrinsics,
        )
        if len(uv) == 4:
            c0, r0 = np.floor(uv.min(axis=0) + 1e-6).astype(int)
            c1, r1 = np.ceil(uv.max(axis=0) - 1e-6).astype(int)
            return max(0, r0), min(h, r1), max(0, c0), min(w, c1)
    m = np.zeros((h, w), bool)
    if snap.region_image is not None:
        m |= snap.region_image >= 0
    if snap.selected_mask is not None:
        m |= snap.selected_mask
    if not m.any():
        return 0, h, 0, w
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    return (
        max(0, rows[0] - margin),
        min(h, rows[-1] + 1 + margin),
        max(0, cols[0] - margin),
        min(w, cols[-1] + 1 + margin),
    )


def segmentation_rgb(snap) -> np.ndarray:
    """Regions in distinct colors over a dimmed camera image (float RGB in [0, 1])."""
    import matplotlib

    base = 0.35 * snap.rgb.astype(float) / 255.0 + 0.25
    if snap.region_image is None:
        return base
    cmap = matplotlib.colormaps["tab20"]
    n = int(snap.region_image.max()) + 1
    colors = np.array([cmap(k % 20)[:3] for k in range(max(n, 1))])
    sel = snap.region_image >= 0
    base[sel] = 0.3 * base[sel] + 0.7 * colors[snap.region_image[sel]]
    return base


def _corner_note(ax, text: str) -> None:
    """A small white note in the lower left corner of a panel (what it cannot show)."""
    ax.text(0.02, 0.02, text, fontsize=7, color="w", transform=ax.transAxes)


def draw_step(snap, path, record: dict | None = None, area_W=None) -> None:
    """Writes the five-panel figure of one decision to `path` (PNG); area_W: the table area
    ((x0, x1), (y0, y1)) in W to show (default: around the segmented regions)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    r0, r1, c0, c1 = crop_box(snap, area_W=area_W)
    seg = segmentation_rgb(snap)

    def shifted(uv):
        return uv - np.array([c0, r0])

    fig, axes = plt.subplots(1, 5, figsize=(17, 3.9))
    titles = [
        "camera view",
        "segmentation + T_e (yellow)",
        "*BBox to uncover (teal)",
        "TOPADJACENTREGION points (green)",
        "selected region (blue)",
    ]
    for ax, title in zip(axes, titles):
        ax.set_title(title, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].imshow(snap.rgb[r0:r1, c0:c1])
    for ax in axes[1:4]:
        ax.imshow(seg[r0:r1, c0:c1])
    # 2: T_e.
    if len(snap.target_estimate_W):
        uv = shifted(project(snap.target_estimate_W, snap.X_WC, *snap.intrinsics))
        if snap.estimate_as_points:
            axes[1].plot(uv[:, 0], uv[:, 1], ".", color=YELLOW, ms=0.8, alpha=0.6)
        else:
            axes[1].plot(
                np.r_[uv[:, 0], uv[:1, 0]], np.r_[uv[:, 1], uv[:1, 1]], "-", color=YELLOW, lw=2
            )
    elif snap.region_image is not None:
        _corner_note(axes[1], "no T_e (target not seen, or taken at once)")
    if snap.region_image is not None:
        for k, name in enumerate(snap.region_names):
            ii, jj = np.nonzero(snap.region_image == k)
            if len(ii):
                axes[1].text(
                    jj.mean() - c0,
                    ii.mean() - r0,
                    name,
                    fontsize=6,
                    color="w",
                    ha="center",
                    va="center",
                )
    if snap.region_image is None:  # a planner without perception (scripted)
        for ax in axes[1:4]:
            _corner_note(ax, "no perception (ground-truth planner)")
    # 3: *BBox.
    if snap.best_bbox_W is not None:
        uv = shifted(project(snap.best_bbox_W, snap.X_WC, *snap.intrinsics))
        axes[2].add_patch(Polygon(uv, closed=True, fill=True, fc=TEAL + (0.45,), ec=TEAL, lw=2))
    elif snap.region_image is not None:
        _corner_note(axes[2], "no *BBox (target not seen or graspable)")
    if len(snap.task_points_W):
        uv = shifted(project(snap.task_points_W, snap.X_WC, *snap.intrinsics))
        n = len(uv)
        sizes = 4 + 30 * (1.0 - np.arange(n) / max(n - 1, 1)) ** 2
        colors = np.where(snap.task_suitable[:n, None], np.array(GREEN), np.array((0.9, 0.1, 0.1)))
        axes[2].scatter(uv[::-1, 0], uv[::-1, 1], s=sizes[::-1], c=colors[::-1], lw=0)
    if snap.task_star is not None:
        p, a = snap.task_star
        uv = shifted(project(np.array([p, p - 0.06 * np.asarray(a)]), snap.X_WC, *snap.intrinsics))
        axes[2].plot(uv[:, 0], uv[:, 1], "-", color="w", lw=1.5)
        axes[2].plot(uv[:1, 0], uv[:1, 1], "*", color="w", ms=10)
    # 4: compared points.
    if len(snap.compared_W):
        uv = shifted(project(snap.compared_W, snap.X_WC, *snap.intrinsics))
        axes[3].plot(uv[:, 0], uv[:, 1], ".", color=GREEN, ms=1.5)
    # 5: the selection.
    img = snap.rgb[r0:r1, c0:c1].astype(float) / 255.0
    if snap.selected_mask is not None:
        m = snap.selected_mask[r0:r1, c0:c1]
        img[m] = 0.35 * img[m] + 0.65 * np.array(BLUE)
    axes[4].imshow(img)
    if snap.grasp_box_W is not None:
        uv = shifted(project(snap.grasp_box_W, snap.X_WC, *snap.intrinsics))
        axes[4].add_patch(Polygon(uv, closed=True, fill=False, ec="w", lw=1.5))
    for ax in axes:
        ax.set_xlim(0, c1 - c0)
        ax.set_ylim(r1 - r0, 0)
    head = (
        snap.title
        if record is None
        else (f"decision {record.get('decision')} (t = {record.get('t')} s): {snap.title}")
    )
    fig.suptitle(_wrap(head, 170), fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _wrap(text: str, width: int) -> str:
    import textwrap

    return "\n".join(textwrap.wrap(text, width)[:3])


def draw_steps(snapshots: list, records: list, out_dir, area_W=None) -> list:
    """decision_<k>.png (k from 1) for every snapshot that is not None; returns the paths."""
    from pathlib import Path

    out = []
    for k, snap in enumerate(snapshots, start=1):
        if snap is None or snap.rgb is None:
            continue
        path = Path(out_dir) / f"decision_{k}.png"
        draw_step(snap, path, records[k - 1] if k - 1 < len(records) else None, area_W)
        out.append(str(path))
    return out
