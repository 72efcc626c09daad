"""The target's known shape T in its frame B (paper 000, Section IV-C): a bag's box or an
object's mesh as top-surface points plus the ordered outline of its top-down silhouette, and
the outline of a 2D point set.

Frame B: origin at the centre of the bag's bottom face, x along its length, y along its
width, z up, top surface at z = thickness.
"""

from dataclasses import dataclass

import numpy as np

from pile_retrieval.systems.geometry2d import rectangle_grid
from pile_retrieval.systems.registration_error import RegistrationError


@dataclass
class Template:
    """The target's known shape in its frame B."""

    # (N, 3) top-surface points in B (top at z = thickness).
    points: np.ndarray
    # (M, 2) ordered closed outline B(T) in B's xy (no repeated first point).
    outline: np.ndarray
    # Height of the top surface above B's origin, m.
    thickness: float


def resample_closed(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` metres along a closed polyline (M, 2)."""
    seg = np.roll(poly, -1, axis=0) - poly
    seg_len = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])
    total = cum[-1]
    n = max(int(round(total / spacing)), 4)
    s = np.arange(n) * (total / n)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(poly) - 1)
    t = (s - cum[k]) / np.maximum(seg_len[k], 1e-12)
    return poly[k] + t[:, None] * seg[k]


def template_from_size(
    size, spacing: float = 0.005, corner_radius: float = 0.0, surface_spacing: float | None = None
) -> Template:
    """T for a bag (box) of size (length x, width y, thickness z): a grid of top-surface points
    at `surface_spacing` (default `spacing`) plus the outline (a rectangle, optionally with
    rounded corners) at `spacing`, in B. The registration uses the outline only; the surface
    grid is what T_e's points are (evaluations use a finer one: evaluation/registration.py)."""
    size = np.asarray(size, dtype=float).ravel()
    if size.shape != (3,) or not np.all(np.isfinite(size)) or np.any(size <= 0):
        raise RegistrationError(f"template size must be 3 positive numbers, got {size.tolist()}")
    if not spacing > 0:
        raise RegistrationError(f"template spacing must be > 0, got {spacing}")
    L, W, H = size
    r = float(np.clip(corner_radius, 0.0, 0.5 * min(L, W)))
    hx, hy = 0.5 * L - r, 0.5 * W - r
    if r > 0:
        a = np.linspace(0, 0.5 * np.pi, 9)
        arcs = []
        for cx, cy, a0 in (
            (hx, hy, 0.0),
            (-hx, hy, 0.5 * np.pi),
            (-hx, -hy, np.pi),
            (hx, -hy, 1.5 * np.pi),
        ):
            arcs.append(np.stack([cx + r * np.cos(a0 + a), cy + r * np.sin(a0 + a)], axis=1))
        poly = np.concatenate(arcs)
    else:
        poly = np.array([[hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])
    outline = resample_closed(poly, spacing)
    if surface_spacing is not None:
        if not surface_spacing > 0:
            raise RegistrationError(f"template surface_spacing must be > 0, got {surface_spacing}")
        spacing = surface_spacing
    grid = rectangle_grid((L, W), spacing)
    if r > 0:
        q = np.abs(grid) - [hx, hy]
        grid = grid[np.linalg.norm(np.maximum(q, 0), axis=1) <= r]
    top = np.concatenate([grid, outline])
    points = np.column_stack([top, np.full(len(top), H)])
    return Template(points=points, outline=outline, thickness=float(H))


def outline_from_points_xy(
    xy: np.ndarray, resolution: float, spacing: float, close_px: int = 1
) -> np.ndarray:
    """Ordered outer outline (M, 2) of a 2D point set: rasterise at `resolution`, close gaps,
    take OpenCV's largest outer contour, resample at `spacing`. Empty if < 3 points."""
    import cv2

    xy = np.asarray(xy, dtype=float)
    if len(xy) < 3:
        return np.zeros((0, 2))
    lo = xy.min(axis=0) - 3 * resolution
    ij = np.floor((xy - lo) / resolution).astype(np.int64)
    shape = ij.max(axis=0) + 4
    img = np.zeros((shape[1], shape[0]), np.uint8)
    img[ij[:, 1], ij[:, 0]] = 255
    if close_px > 0:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * close_px + 1,) * 2)
        img = cv2.morphologyEx(img, cv2.MORPH_CLOSE, k)
    contours, _ = cv2.findContours(img, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    c = max(contours, key=cv2.contourArea).reshape(-1, 2).astype(float)
    poly = lo + (c + 0.5) * resolution
    if len(poly) < 3:
        return poly
    return resample_closed(poly, spacing)


def template_from_mesh(
    vertices: np.ndarray,
    triangles: np.ndarray,
    spacing: float = 0.005,
    X_BM: np.ndarray | None = None,
) -> Template:
    """T for an object mesh (vertices in its frame M, z up; X_BM an optional 4x4 pose of M in
    B): the surface seen from above (the highest sampled point per `spacing` cell, via Open3D's
    uniform surface sampling) and the outline of its top-down silhouette. B's origin is put at
    the centre of the silhouette's bounding box on the mesh's lowest z."""
    import open3d as o3d

    v = np.asarray(vertices, dtype=float)
    f = np.asarray(triangles, dtype=np.int32)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 3 or f.ndim != 2 or f.shape[1] != 3:
        raise RegistrationError("template mesh needs (N, 3) vertices and (F, 3) triangles")
    if X_BM is not None:
        v = v @ np.asarray(X_BM)[:3, :3].T + np.asarray(X_BM)[:3, 3]
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    area = mesh.get_surface_area()
    n = int(np.clip(20 * area / spacing**2, 1000, 200000))
    pts = np.asarray(mesh.sample_points_uniformly(number_of_points=n).points)
    cell = np.floor(pts[:, :2] / spacing).astype(np.int64)
    order = np.lexsort((-pts[:, 2], cell[:, 1], cell[:, 0]))
    cs = cell[order]
    first = np.ones(len(cs), bool)
    first[1:] = np.any(cs[1:] != cs[:-1], axis=1)
    top = pts[order[first]]
    outline = outline_from_points_xy(pts[:, :2], spacing / 2, spacing)
    lo, hi = pts[:, :2].min(axis=0), pts[:, :2].max(axis=0)
    centre = np.array([*(0.5 * (lo + hi)), pts[:, 2].min()])
    top = top - centre
    outline = outline - centre[:2]
    return Template(
        points=np.concatenate(
            [top, np.column_stack([outline, np.full(len(outline), top[:, 2].max())])]
        ),
        outline=outline,
        thickness=float(top[:, 2].max()),
    )
