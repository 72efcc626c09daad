"""Relations between bags as the simulator knows them: one definition of each.

    on_top       a lies on top of b: their footprints on the table overlap by >= MIN_STACK_AREA
                 and a is higher over most of the overlap (a lies over b, touching or not);
                 without such an overlap, a and b touch and b supports a there (the direction
                 from b's closest point to a's within acos(MIN_SUPPORT_VERTICAL) of vertical:
                 a bag leaning on another's edge). Bags touching side by side are on top of
                 neither. At most one direction per pair.
    covering     the bags on top of the target, top first;
    blocking     the bags that must go before the target is free: covering it, covering those,
                 and so on, ordered so that each comes after every bag lying on it;
    in_pile      the bag's centre lies within PILE_MARGIN of the pile area;
    in_drop_bin  the bag's centre lies inside the drop bin's walls;
    at_place     the bag's centre lies within PLACE_TOLERANCE of the place in the table plane,
                 its lowest point low enough to rest on the table (not hanging in the gripper);
    at_rest      no part of the bag moves faster than REST_SPEED.

The oracle, the scripted planner, the success check and the perception scores all use these.

Frames: W world (z up, table top z = 0).
"""

import math

import cv2
import numpy as np

from pile_retrieval.models.world import BIN_INNER, PILE_MARGIN, in_pile_area

# on_top: smallest footprint overlap that makes one bag lie over another, m^2, and the
# smallest vertical component of the contact direction for a bag leaning on another.
MIN_STACK_AREA = 5e-4
MIN_SUPPORT_VERTICAL = 0.5
# Geometries closer than this touch, m (QueryObject signed distances).
CONTACT_GAP = 0.004
# at_place: largest horizontal distance from the place, m, and the highest lowest point that
# still rests on the table, m.
PLACE_TOLERANCE = 0.04
PLACE_MAX_BOTTOM = 0.03
# at_rest: largest speed of any part of a resting bag, m/s.
REST_SPEED = 0.01


def _mid_height(X: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Height of a box's mid-plane (through its centre, normal to its z axis: the thickness)
    above points xy; the centre height for a box standing on its side."""
    n, p = X[:3, 2], X[:3, 3]
    if abs(n[2]) < 0.2:
        return np.full(len(xy), p[2])
    return p[2] - (n[0] * (xy[:, 0] - p[0]) + n[1] * (xy[:, 1] - p[1])) / n[2]


def _box_xy(X: np.ndarray, size) -> np.ndarray:
    s = np.asarray(size, float) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s
    return (c @ X[:3, :3].T + X[:3, 3])[:, :2]


def stacked_area(cells_a: list, cells_b: list, cell: float = 0.002) -> tuple:
    """(area where a is above b, area where b is above a), m^2: the overlap of the two bags'
    footprints on the table plane (convex hull of each cell box's corners projected on xy,
    rasterised on a `cell` grid), split by which mid-plane is higher there.
    cells_*: [(X_WC 4x4, size)] of the boxes (BagState.cells)."""
    up = down = 0.0
    for Xa, sa in cells_a:
        Xa = np.asarray(Xa)
        ca = _box_xy(Xa, sa)
        for Xb, sb in cells_b:
            Xb = np.asarray(Xb)
            cb = _box_xy(Xb, sb)
            lo = np.maximum(ca.min(0), cb.min(0))
            hi = np.minimum(ca.max(0), cb.max(0))
            if np.any(hi <= lo):
                continue
            n = np.ceil((hi - lo) / cell).astype(int) + 1
            masks = []
            for c in (ca, cb):
                m = np.zeros((n[1], n[0]), np.uint8)
                hull = cv2.convexHull(np.round((c - lo) / cell).astype(np.int32))
                cv2.fillConvexPoly(m, hull, 1)
                masks.append(m > 0)
            rows, cols = np.nonzero(masks[0] & masks[1])
            if len(rows) == 0:
                continue
            xy = lo + np.stack([cols, rows], 1) * cell
            above = _mid_height(Xa, xy) > _mid_height(Xb, xy)
            up += above.sum() * cell**2
            down += (~above).sum() * cell**2
    return up, down


def geometry_bag_map(handles) -> dict:
    """GeometryId -> bag name for every proximity geometry of the bags of a built station
    (diagrams.station.StationHandles): the rigid cells' spheres, the FEM bags' meshes and the
    objects' convex pieces (by object name)."""
    from pydrake.geometry import Role

    plant = handles.plant
    by_instance = {int(mi): name for name, mi in handles.bag_instances.items()}
    by_instance.update({int(mi): name for name, mi in handles.object_instances.items()})
    out = {}
    for gid in handles.scene_graph.model_inspector().GetAllGeometryIds(Role.kProximity):
        body = plant.GetBodyFromFrameId(handles.scene_graph.model_inspector().GetFrameId(gid))
        name = None if body is None else by_instance.get(int(body.model_instance()))
        if name is not None:
            out[gid] = name
    model = plant.deformable_model()
    for name, body_id in handles.bag_deformables.items():
        out[model.GetGeometryId(body_id)] = name
    return out


def contact_normals(query_object, geometry_bag: dict, max_gap: float = CONTACT_GAP) -> dict:
    """{(a, b): largest vertical component of the unit direction from b up to a} over the
    geometry pairs of bags a != b closer than max_gap (QueryObject signed distances): the bags
    that touch, and how much b is below a where they do (1: b right under a, -1: above)."""
    out: dict[tuple[str, str], float] = {}
    for pair in query_object.ComputeSignedDistancePairwiseClosestPoints(max_gap):
        a = geometry_bag.get(pair.id_A)
        b = geometry_bag.get(pair.id_B)
        if a is None or b is None or a == b:
            continue
        nz = float(np.asarray(pair.nhat_BA_W)[2])  # from B towards A
        out[(a, b)] = max(out.get((a, b), -1.0), nz)
        out[(b, a)] = max(out.get((b, a), -1.0), -nz)
    return out


def on_top(bags: dict, contacts: dict, pairs=None, min_area: float = MIN_STACK_AREA) -> set:
    """{(upper, lower)}: the on-top relation (module docstring) over `pairs` (unordered name
    pairs; default every pair of `bags`, name -> BagState); contacts from contact_normals.
    min_area is the relation's MIN_STACK_AREA; other values only measure how the perception
    scores depend on it (evaluation.perception)."""
    out = set()
    names = sorted(bags)
    if pairs is None:
        pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    for a, b in sorted(tuple(sorted(p)) for p in pairs):
        up, down = stacked_area(bags[a].cells, bags[b].cells)
        if max(up, down) >= min_area:
            out.add((a, b) if up >= down else (b, a))
        elif contacts.get((a, b), -1) >= MIN_SUPPORT_VERTICAL:
            out.add((a, b))
        elif contacts.get((b, a), -1) >= MIN_SUPPORT_VERTICAL:
            out.add((b, a))
    return out


def covering(bags: dict, relation: set, target: str) -> list:
    """Names of the bags on top of `target`, highest first."""
    return sorted((a for a, b in relation if b == target), key=lambda n: -bags[n].top_z)


def blocking(bags: dict, relation: set, target: str) -> list:
    """The bags that must go before the target is free: those covering it, the bags covering
    those, and so on. Ordered so that each bag comes after every bag lying on it (the first has
    nothing on top), higher bags first among the free ones; a cycle is broken at the highest."""
    above: dict[str, set[str]] = {}
    for a, b in relation:
        above.setdefault(b, set()).add(a)
    need, todo = set(), [target]
    while todo:
        for m in above.get(todo.pop(), ()):
            if m not in need and m != target:
                need.add(m)
                todo.append(m)
    order, left = [], set(need)
    while left:
        free = [n for n in left if not (above.get(n, set()) & left)] or list(left)
        nxt = max(free, key=lambda n: bags[n].top_z)
        order.append(nxt)
        left.remove(nxt)
    return order


def in_pile(bag) -> bool:
    return in_pile_area(bag.p_WO, PILE_MARGIN)


def in_drop_bin(bag, drop) -> bool:
    p = bag.p_WO
    hx, hy = BIN_INNER[0] / 2, BIN_INNER[1] / 2
    return bool(abs(p[0] - drop[0]) <= hx and abs(p[1] - drop[1]) <= hy)


def at_place(bag, place) -> bool:
    p = bag.p_WO
    return bool(
        math.hypot(p[0] - place[0], p[1] - place[1]) <= PLACE_TOLERANCE
        and bag.bottom_z <= PLACE_MAX_BOTTOM
    )


def at_rest(bag) -> bool:
    """Resting (a bag whose speed is not known, nan, is not)."""
    return bool(bag.speed <= REST_SPEED)
