"""The per-decision step figure (paper 000, Fig. 4): one PNG row of five panels drawn from a
DecisionSnapshot after the simulation (matplotlib, Agg backend):

    1 camera view
    2 segmentation with the target estimate T_e (yellow)
    3 the best bounding box to uncover, *BBox (teal); for nbo-task also the ranked candidate
      grasps' contact points (task-suitable green, the others red, the first ranked largest)
      and the task grasp chosen (white star, its approach as a line)
    4 the points TOPADJACENTREGION compared (green)
    5 the region selected (blue) with the chosen grasp's box (orange and labelled when the
      grasp yields: episode.json's grasp "yielding" > 0); for a push decision, the push
      instead: an orange arrow from its start along its direction for its distance, the pushed
      region's footprint as it is (solid) and shifted by the predicted displacement (dashed)

The push and the grasp's yielding come from the decision's episode.json record (its "kind",
info["push"], info["grasp"]["yielding"]), which draw_step gets beside the snapshot.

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
ORANGE = (1.0, 0.55, 0.0)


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
    # What stands above the table that no region explains (Segmentation.unexplained: a wall,
    # the drop bin), (N, 3) in W: drawn as an obstacle on the segmentation.
    unexplained_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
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


def push_of(record: dict | None) -> dict | None:
    """The push of a decision's episode.json record (its info["push"]) when the decision is a
    push ("kind" "push"), else None."""
    if not record or record.get("kind") != "push":
        return None
    return (record.get("info") or {}).get("push") or None


def yielding_of(record: dict | None) -> float:
    """How far the chosen grasp yields (m; 0 for an ordinary grasp or without a record)."""
    info = (record or {}).get("info") or {}
    grasp = info.get("grasp") or (record or {}).get("grasp") or {}
    return float(grasp.get("yielding") or 0.0)


def push_arrow_W(push: dict) -> np.ndarray:
    """(2, 3) in W: the push's start point and where it ends, `distance` along the unit
    `direction` (W's xy) at the start's height (the table's, z = 0, for a start in xy only)."""
    p = np.zeros(3)
    start = np.asarray(push["start"], float).ravel()
    p[: len(start)] = start[:3]
    d = np.asarray(push["direction"], float).reshape(2)
    d = d / np.linalg.norm(d)
    return np.array([p, p + float(push["distance"]) * np.r_[d, 0.0]])


def pixel_shift(snap, p_W, d_xy) -> np.ndarray:
    """(2,) image shift (du, dv) of a displacement d_xy (W's xy, m) of the point p_W: the
    overhead camera sees a footprint shifted rigidly by it (nearly) by this many pixels."""
    p = np.zeros(3)
    p[: len(np.ravel(p_W))] = np.ravel(p_W)[:3]
    q = p + np.r_[np.asarray(d_xy, float).reshape(2), 0.0]
    uv = project(np.array([p, q]), snap.X_WC, *snap.intrinsics)
    return uv[1] - uv[0] if len(uv) == 2 else np.zeros(2)


def pushed_mask(snap, push: dict) -> np.ndarray | None:
    """(H, W) mask of the pushed region: its segmentation region, else the selected mask."""
    r = push.get("region")
    if snap.region_image is not None and r is not None:
        return snap.region_image == int(r)
    return snap.selected_mask


def _draw_push(ax, snap, push: dict, corner) -> None:
    """The push on the panel `ax` (image cropped at corner (c0, r0)): the arrow, the footprint
    (solid) and the footprint shifted by the predicted displacement (dashed), orange."""
    uv = project(push_arrow_W(push), snap.X_WC, *snap.intrinsics) - np.asarray(corner)
    if len(uv) == 2:
        ax.annotate(
            "",
            xy=uv[1],
            xytext=uv[0],
            arrowprops=dict(arrowstyle="-|>", color=ORANGE, lw=2, mutation_scale=14),
        )
    mask = pushed_mask(snap, push)
    if mask is None or not mask.any():
        return
    rows, cols = np.mgrid[0 : mask.shape[0], 0 : mask.shape[1]]
    du, dv = pixel_shift(snap, push["start"], push.get("predicted_displacement") or (0, 0))
    for (su, sv), style in (((0.0, 0.0), "solid"), ((du, dv), "dashed")):
        ax.contour(
            cols - corner[0] + su,
            rows - corner[1] + sv,
            mask.astype(float),
            levels=[0.5],
            colors=[ORANGE],
            linewidths=1.5,
            linestyles=style,
        )
    moved = np.linalg.norm(push.get("predicted_displacement") or (0, 0))
    ax.set_title(
        f"push {100 * float(push['distance']):.1f} cm (orange), "
        f"predicted {100 * moved:.1f} cm (dashed)",
        fontsize=9,
    )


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
    if len(snap.unexplained_W):
        titles[1] += ", no region (red x)"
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
    if len(snap.unexplained_W):  # a wall: no region, an obstacle all the same
        uv = shifted(project(snap.unexplained_W[::4], snap.X_WC, *snap.intrinsics))
        axes[1].plot(uv[:, 0], uv[:, 1], "x", color="#d62728", ms=1.0, alpha=0.5)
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
    yielding = yielding_of(record)
    if snap.grasp_box_W is not None:
        uv = shifted(project(snap.grasp_box_W, snap.X_WC, *snap.intrinsics))
        ec = ORANGE if yielding > 0 else "w"
        axes[4].add_patch(Polygon(uv, closed=True, fill=False, ec=ec, lw=1.5))
    if yielding > 0:
        axes[4].set_title(f"selected region (blue), yielding {100 * yielding:.1f} cm", fontsize=9)
        _corner_note(axes[4], f"yielding grasp: {100 * yielding:.1f} cm (orange box)")
    push = push_of(record)
    if push is not None and push.get("start") is not None:
        _draw_push(axes[4], snap, push, (c0, r0))
    for ax in axes:
        ax.set_xlim(0, c1 - c0)
        ax.set_ylim(r1 - r0, 0)
    what = snap.title
    if push is not None:
        what = f"push {record.get('what')}: {push.get('reason') or record.get('reason')}"
    head = (
        what
        if record is None
        else (f"decision {record.get('decision')} (t = {record.get('t')} s): {what}")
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
