"""Push planning from the camera's view: the pushes that could free a region of the Scene, their
outcome predicted on the 2-D scene model, and the choice among them by a policy (PushConfig).

A push: the closed gripper goes down beside a region at a start point (outside the region's
edge, its fingertips at the bag's mid-height), moves along a direction in the table plane for
the push's distance plus the standoff (so that the region moves by the distance), and retreats.

- Candidates (push_candidates): for every region not to be left alone, directions away from
  each neighbour and along the region's principal axes both ways (out of a tight row, or along
  it), from behind the region on the line through its centroid; and end pushes, from the middle
  of each end of its long axis (or off it, towards where the push turns, where the gripper
  does not fit there) along that axis turned by skew_deg either way (a bag flush along a wall
  slides off it diagonally; the push turns it too, which the prediction, a translation,
  leaves out); each at the configured distances; kept only where the closed
  gripper fits at the start point (nothing seen under its footprint reaches the push height),
  where the gripper's path and the region's centroid stay in the pile area, and where the push
  does not repeat one made since the last successful pick (Exclusions.near_pushed: the same
  region pushed the same way by as far or less did not give the grasp it was made for; a
  longer push may).
- Prediction (predict_push): the region's footprint and height image, and those of the regions
  lying on it (transitively), shift rigidly on the TableGrid by the push; another region that
  the moving footprint runs into (a new overlap beyond contact_overlap) joins the push from
  there on, moving by less (a row pushed together), up to max_chain of them; one more, or a
  wall (Scene.unknown: what stands above the table that no region explains), stops it:
  the push is `shortened`, or `blocked` when it stops before min_distance. The on-top graph is
  kept as it is. On the predicted Scene, VALIDGRASP and VALIDGRASPOBST (Scene.graspable) say
  which regions of interest become graspable: the target and the regions on its branch
  (everything lying on the target, transitively), or without a target seen the pushed regions
  and their neighbours.
- Afterwards (measured_displacement): the pushed region found again in the next image, and its
  displacement, to set against the predicted one.
- Policies (plan_push): "target_branch", most graspable regions of interest, the target first;
  "free_space" (Danielczuk et al. 2018, "Linear Push Policies to Increase Grasp Access for
  Robot Bin Picking"), the largest free fraction of a ring around the pushed footprint (free:
  no other region, inside the pile area). Ties go to a seeded draw.

Frames: W world (z up, table top z = 0). A direction is a unit vector in W's xy.
"""

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from pile_retrieval.models.world import in_pile_area
from pile_retrieval.systems.geometry2d import in_rotated_rectangle
from pile_retrieval.systems.grasping import reduce_to_image
from pile_retrieval.systems.push_types import PushConfig, PushDecision, check_push_config
from pile_retrieval.systems.region_refinement import principal_axes
from pile_retrieval.systems.scene import Scene, regions_above
from pile_retrieval.systems.segmentation_types import Region, Segmentation
from pile_retrieval.systems.table_grid import TableGrid


@dataclass
class PushCandidate:
    """A push of one region, as the robot would make it."""

    # Index of the pushed region in the Scene.
    region_index: int
    # Where the closed gripper goes down in W: the centre of its fingertips, at the push
    # height (the bag's mid-height), m.
    p_W_start: np.ndarray
    # Unit direction of the push in W's xy, (2,).
    direction: np.ndarray
    # How far the region is to move, m (the gripper moves this plus the standoff).
    distance: float
    # Gap along the direction between the closed fingers and the region at the start, m
    # (PushConfig.standoff; more for an end push, whose fingers meet the end at an angle).
    standoff: float = 0.0


@dataclass
class PushPrediction:
    """What the 2-D scene model predicts a push does."""

    # The predicted displacement of the pushed footprint in W's xy, m, (2,): zero when blocked.
    displacement: np.ndarray
    # Another region stops the push before PushConfig.min_distance (nothing moves) ...
    blocked: bool
    # ... or after it, before the planned distance (the region moves as far as it can).
    shortened: bool
    # The regions that move: the pushed one and those lying on it, transitively.
    moved: list
    # The regions of interest (the target first, then its branch) graspable afterwards.
    graspable: list
    # Free fraction of the ring of PushConfig.free_space_radius around the moved footprint.
    free_space: float


# ---------------------------------------------------------------------------------------------
# Candidates


def moving_set(scene: Scene, i: int) -> frozenset:
    """The regions a push of region i moves: i and every region lying on it, transitively."""
    return frozenset(regions_above(scene, [i]))


def neighbours(scene: Scene, i: int) -> list:
    """The regions that may stand in the way of a push of region i: those near it that are
    neither its supports nor moved with it."""
    return sorted(scene.obstacle_set(i) - moving_set(scene, i))


def centroid_xy(scene: Scene, i: int) -> np.ndarray:
    """The centroid of region i's footprint in W's xy, m."""
    ii, jj = np.nonzero(scene.occ[i])
    return scene.bank.grid.to_world_xy(ii.mean(), jj.mean())


def push_directions(scene: Scene, i: int, merge_angle_deg: float) -> list:
    """Unit directions to push region i along: away from each neighbour's centroid, then along
    the footprint's principal axes both ways; one of those within merge_angle_deg of another
    kept before it is dropped."""
    c = centroid_xy(scene, i)
    raw = [c - centroid_xy(scene, k) for k in neighbours(scene, i)]
    ii, jj = np.nonzero(scene.occ[i])
    if len(ii) >= 3:
        for a in principal_axes(scene.bank.grid.to_world_xy(ii, jj)):
            raw.extend([a, -a])
    cos_merge = math.cos(math.radians(merge_angle_deg))
    out: list = []
    for d in raw:
        n = float(np.hypot(*d))
        if n > 1e-9 and all(float(d @ e) / n < cos_merge for e in out):
            out.append(np.asarray(d, float) / n)
    return out


def push_height(scene: Scene, i: int) -> float:
    """The bag's mid-height, m: half-way between its top (Scene.top_height) and what it lies on
    (the median height of its supports under it, the table's 0 elsewhere)."""
    support = scene.support_height(i, give_way=True)[scene.occ[i]]
    bottom = float(np.median(support)) if len(support) else 0.0
    return 0.5 * (scene.top_height(i) + bottom)


def rear_contact(scene: Scene, i: int, a: np.ndarray, offset: float = 0.0) -> np.ndarray:
    """Where a push along `a` meets region i: its rearmost pixel's edge within the pads'
    width of the line along a through its centroid (moved `offset` m across a, to the left of
    it), on that line; (2,) in W's xy."""
    g = scene.bank.grid
    ii, jj = np.nonzero(scene.occ[i])
    xy = g.to_world_xy(ii, jj)
    n = np.array([-a[1], a[0]])
    c = xy.mean(axis=0) + offset * n
    along, across = (xy - c) @ a, (xy - c) @ n
    band = np.abs(across) <= scene.bank.gripper.pad_width / 2
    back = float(along[band].min() if band.any() else along.min()) - g.resolution / 2
    return c + back * a


def start_point(
    scene: Scene, i: int, d: np.ndarray, cfg: PushConfig, contact=None, standoff=None
) -> np.ndarray:
    """Where the closed gripper's fingertips go down to push region i along d: the standoff
    (default PushConfig.standoff) and a finger's thickness (the closed fingers' half depth)
    back along d from the contact point (default: rear_contact along d), at the push height;
    (3,) in W."""
    e = rear_contact(scene, i, d) if contact is None else contact
    gap = cfg.standoff if standoff is None else standoff
    xy0 = e - (gap + scene.bank.gripper.finger_thickness) * d
    return np.array([xy0[0], xy0[1], push_height(scene, i)])


def end_pushes(scene: Scene, i: int, cfg: PushConfig, tops: np.ndarray) -> list:
    """(direction, start point, standoff) of region i's end pushes (PushConfig.skew_deg): at
    the middle of each end of its long axis a, along a turned by +-skew_deg; the standoff
    grows by what the turned fingers' corner reaches ahead of their middle. Where the closed
    gripper does not fit there (`tops`, gripper_fits: the fingers behind an end flush along a
    wall, the push turned off it, would stand on the wall), the contact moves along the end
    towards the side the push turns to, by a quarter and then half a pad's width."""
    ii, jj = np.nonzero(scene.occ[i])
    if cfg.skew_deg <= 0 or len(ii) < 3:
        return []
    a = principal_axes(scene.bank.grid.to_world_xy(ii, jj))[0]
    t = math.radians(cfg.skew_deg)
    s, c = math.sin(t), math.cos(t)
    gap = cfg.standoff + 0.5 * (scene.bank.gripper.pad_width + 2 * cfg.clearance) * math.tan(t)
    shifts = (0.0, 0.25 * scene.bank.gripper.pad_width, 0.5 * scene.bank.gripper.pad_width)
    out = []
    for ax in (a, -a):
        for sign in (1.0, -1.0):
            d = np.array([c * ax[0] - sign * s * ax[1], sign * s * ax[0] + c * ax[1]])
            for shift in shifts:
                e = rear_contact(scene, i, ax, offset=sign * shift)
                p = start_point(scene, i, d, cfg, contact=e, standoff=gap)
                if gripper_fits(scene, tops, p, d, cfg):
                    out.append((d, p, gap))
                    break
    return out


def gripper_fits(scene: Scene, tops: np.ndarray, p_W: np.ndarray, d, cfg: PushConfig) -> bool:
    """Whether the closed gripper's footprint at p_W (its two fingers together, their pads
    facing along d), grown by the clearance, lies on the grid with everything seen under it
    (`tops`: the highest surface of every region) below the push height p_W[2]."""
    g, grip = scene.bank.grid, scene.bank.gripper
    length = 2 * grip.finger_thickness + 2 * cfg.clearance
    width = grip.pad_width + 2 * cfg.clearance
    reach = 0.5 * math.hypot(length, width)
    lo = g.to_pixel(np.array([[p_W[0] - reach, p_W[1] - reach, 0.0]]))
    hi = g.to_pixel(np.array([[p_W[0] + reach, p_W[1] + reach, 0.0]]))
    if not (g.inside(lo[0], lo[1])[0] and g.inside(hi[0], hi[1])[0]):
        return False
    ii, jj = np.mgrid[lo[0][0] : hi[0][0] + 1, lo[1][0] : hi[1][0] + 1]
    ii, jj = ii.ravel(), jj.ravel()
    yaw = math.atan2(d[1], d[0])
    inside = in_rotated_rectangle(g.to_world_xy(ii, jj), p_W[0], p_W[1], length, width, yaw)
    return bool((tops[ii[inside], jj[inside]] < p_W[2]).all())


def path_in_pile_area(scene: Scene, cand: PushCandidate, cfg: PushConfig) -> bool:
    """Whether the gripper's path (every centimetre of it, its end included) and the pushed
    region's centroid after the push lie in the pile area."""
    travel = cand.distance + cand.standoff
    steps = np.linspace(0.0, travel, max(2, int(math.ceil(travel / 0.01)) + 1))
    path = cand.p_W_start[:2] + steps[:, None] * cand.direction
    end = centroid_xy(scene, cand.region_index) + cand.distance * cand.direction
    return all(in_pile_area(p) for p in path) and in_pile_area(end)


def pushable(scene: Scene) -> list:
    """The regions push planning may push: seen on the grid and not to be left alone."""
    return [i for i in range(len(scene)) if scene.occ[i].any() and not scene.leave_alone(i)]


def seen_tops(scene: Scene) -> np.ndarray:
    """The highest surface seen at every grid pixel: every region's and what no region explains
    (Scene.unknown), the table's 0 elsewhere."""
    tops = scene.unknown.copy()
    for h in scene.height:
        np.maximum(tops, h, out=tops)
    return tops


def push_allowed(scene: Scene, cand: PushCandidate, cfg: PushConfig) -> bool:
    """Whether a push may be made: not near an excluded push (Exclusions.near_push), not a
    repeat of one made since the last successful pick (Exclusions.near_pushed), and with the
    gripper's path and the region's centroid after it in the pile area (path_in_pile_area)."""
    c = centroid_xy(scene, cand.region_index)
    angle = math.atan2(cand.direction[1], cand.direction[0])
    ex = scene.exclusions
    return (
        not ex.near_push(cand.p_W_start[0], cand.p_W_start[1], angle)
        and not ex.near_pushed(c[0], c[1], angle, cand.distance)
        and path_in_pile_area(scene, cand, cfg)
    )


def push_candidates(scene: Scene, cfg: PushConfig, regions=None) -> list:
    """Every PushCandidate of the scene (module docstring), by region, direction, distance;
    of the pushable regions in `regions` only, when given."""
    tops = seen_tops(scene)
    out = []
    for i in pushable(scene):
        if regions is not None and i not in regions:
            continue
        starts = [
            (d, start_point(scene, i, d, cfg))
            for d in push_directions(scene, i, cfg.merge_angle_deg)
        ]
        pushes = [(d, p, cfg.standoff) for d, p in starts if gripper_fits(scene, tops, p, d, cfg)]
        for d, p, gap in pushes + end_pushes(scene, i, cfg, tops):  # end pushes fit already
            for dist in cfg.distances:
                cand = PushCandidate(i, p, d, float(dist), gap)
                if push_allowed(scene, cand, cfg):
                    out.append(cand)
    return out


# ---------------------------------------------------------------------------------------------
# Prediction


def shift_image(img: np.ndarray, di: int, dj: int) -> np.ndarray:
    """img moved by di rows and dj columns, what comes in empty (zero)."""
    out = np.zeros_like(img)
    H, W = img.shape
    src = img[max(-di, 0) : H - max(di, 0), max(-dj, 0) : W - max(dj, 0)]
    out[max(di, 0) : max(di, 0) + src.shape[0], max(dj, 0) : max(dj, 0) + src.shape[1]] = src
    return out


def pixel_shift(grid: TableGrid, displacement: np.ndarray) -> tuple:
    """(rows, columns) of the grid nearest a displacement in W's xy, m."""
    return int(round(displacement[1] / grid.resolution)), int(
        round(displacement[0] / grid.resolution)
    )


def _overlaps(scene: Scene, foot: np.ndarray, others: list) -> np.ndarray:
    """Pixels of `foot` over each region of `others`."""
    return np.array([int((foot & scene.occ[m]).sum()) for m in others], int)


def push_travel(scene: Scene, moved: frozenset, d: np.ndarray, limit: float, cfg) -> tuple:
    """(how far the pushed regions go along d, m, at most `limit`; {region: how far it moves,
    m}), in steps of one pixel. The moving footprint may not overlap a region that does not
    move (and that no moving region lies on) by contact_overlap more than it did at the start;
    where it would, that region joins the push (it and what lies on it move from there on, by
    less) while fewer than PushConfig.max_chain have joined, else the push stops there. The
    unexplained obstacle (Scene.unknown, a wall) never joins: the push stops where the moving
    footprint would run into it."""
    g = scene.bank.grid
    res, tol = g.resolution, cfg.contact_overlap / g.resolution**2
    joined_at = {k: 0 for k in moved}  # the step from which each region moves

    def still():
        below = set().union(*(scene.below[k] for k in joined_at))
        return [m for m in range(len(scene)) if m not in joined_at and m not in below]

    def travel(k):
        return min(k * res, limit)

    def foot_at(k):
        out = np.zeros(g.shape, bool)
        for m, k0 in joined_at.items():
            out |= shift_image(scene.occ[m], *pixel_shift(g, (travel(k) - travel(k0)) * d))
        return out

    others = still()
    base = _overlaps(scene, scene.union(joined_at), others)
    wall = scene.wall
    wall_base = int((scene.union(joined_at) & wall).sum())
    n, chain, k = int(math.ceil(limit / res)), 0, 1
    while k <= n:
        foot = foot_at(k)
        if int((foot & wall).sum()) - wall_base > tol:  # a wall does not move
            k -= 1
            break
        grow = _overlaps(scene, foot, others) - base
        if not len(grow) or grow.max() <= tol:
            k += 1
            continue
        if chain >= cfg.max_chain:
            k -= 1
            break
        chain += 1
        for m in moving_set(scene, others[int(np.argmax(grow))]):
            joined_at.setdefault(m, k - 1)
        others = still()
        base = _overlaps(scene, scene.union(joined_at), others)
        wall_base = int((scene.union(joined_at) & wall).sum())
    k = min(k, n)
    return travel(k), {m: travel(k) - travel(k0) for m, k0 in joined_at.items()}


def predicted_scene(scene: Scene, shifts: dict) -> Scene:
    """The Scene with the occupancy and height images (and estimated centres and footprints)
    of the regions in `shifts` ({region: (rows, columns)}) shifted; the rest, and the on-top
    graph, as they are."""
    occ = [shift_image(o, *shifts[k]) if k in shifts else o for k, o in enumerate(scene.occ)]
    height = [shift_image(h, *shifts[k]) if k in shifts else h for k, h in enumerate(scene.height)]
    out = Scene(
        scene.bank,
        occ,
        height,
        scene.area,
        scene.on_top,
        scene.names,
        scene.exclusions,
        scene.target,
        scene.cut,
        scene.view,
        scene.unknown,
    )
    for k, (ci, cj) in scene.centres.items():
        if k in shifts:
            out.centre_on(k, shift_image(scene.footprints[k], *shifts[k]))
        else:
            out.centres[k], out.footprints[k] = (ci, cj), scene.footprints[k]
    return out


def regions_of_interest(scene: Scene, moved: frozenset) -> list:
    """Whose grasps a push is scored by: the target and its branch (the regions lying on it,
    transitively), the target first; without a target seen, the moved regions and their
    neighbours."""
    t = scene.target
    if t is not None:
        return [t] + sorted(regions_above(scene, [t]) - {t})
    near = set(moved).union(*(neighbours(scene, k) for k in moved))
    return sorted(near)


def graspable_regions(scene: Scene, regions: list) -> list:
    """The regions of `regions` that pass VALIDGRASPOBST on the scene."""
    return [k for k in regions if scene.graspable(k) is not None]


@functools.lru_cache(maxsize=4)
def pile_area_mask(grid: TableGrid) -> np.ndarray:
    """Bool grid image: the pixels whose centres lie in the pile area."""
    xs, ys = grid.pixel_centers()
    flat = [in_pile_area((x, y)) for x, y in zip(xs.ravel(), ys.ravel())]
    return np.array(flat, bool).reshape(grid.shape)


def free_space(scene: Scene, moved: frozenset, radius: float) -> float:
    """Free fraction of the ring `radius` wide around the moved regions' footprint: pixels in
    the pile area that no other region occupies."""
    foot = scene.union(moved).astype(np.uint8)
    r = max(1, int(round(radius / scene.bank.grid.resolution)))
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2)
    ring = cv2.dilate(foot, disk).astype(bool) & ~foot.astype(bool)
    others = scene.obstacles(k for k in range(len(scene)) if k not in moved)
    free = ring & ~others & pile_area_mask(scene.bank.grid)
    return float(free.sum() / ring.sum()) if ring.any() else 0.0


def predict_push(scene: Scene, cand: PushCandidate, cfg: PushConfig) -> PushPrediction:
    """The outcome of a push on the 2-D scene model (module docstring)."""
    g = scene.bank.grid
    travel, by = push_travel(
        scene, moving_set(scene, cand.region_index), cand.direction, cand.distance, cfg
    )
    blocked = travel < min(cfg.min_distance, cand.distance)
    shifts = {} if blocked else {m: pixel_shift(g, t * cand.direction) for m, t in by.items()}
    shifts = {m: s for m, s in shifts.items() if s != (0, 0)}
    after = predicted_scene(scene, shifts) if shifts else scene
    di, dj = shifts.get(cand.region_index, (0, 0))
    moved = frozenset(by)
    return PushPrediction(
        displacement=np.array([dj * g.resolution, di * g.resolution]),
        blocked=bool(blocked),
        shortened=bool(not blocked and travel < cand.distance),
        moved=sorted(moved),
        graspable=graspable_regions(after, regions_of_interest(scene, moved)),
        free_space=free_space(after, moved, cfg.free_space_radius),
    )


# ---------------------------------------------------------------------------------------------
# Policies


def policy_key(scene: Scene, cand: PushCandidate, pred: PushPrediction, policy: str) -> tuple:
    """What a policy maximises, most important first: "target_branch", whether the target
    becomes graspable, then how many regions of interest do, then the shorter push, then the
    free space; "free_space", the free space, then the target's and the other regions'
    grasps, then the shorter push."""
    target_ok = float(scene.target is not None and scene.target in pred.graspable)
    space = round(pred.free_space, 6)
    n = float(len(pred.graspable))
    if policy == "free_space":
        return (space, target_ok, n, -cand.distance)
    return (target_ok, n, -cand.distance, space)


def plan_push(scene: Scene, cfg: PushConfig, regions=None) -> PushDecision:
    """The push the configured policy prefers among the candidates (of `regions` only, when
    given) that are not predicted blocked (ties: a draw seeded by PushConfig.seed), or a
    PushDecision without one."""
    check_push_config(cfg)
    cands = push_candidates(scene, cfg, regions)
    preds = [predict_push(scene, c, cfg) for c in cands]
    draw = np.random.default_rng(cfg.seed).permutation(len(cands))
    ok = [k for k in range(len(cands)) if not preds[k].blocked]
    if not ok:
        why = "every candidate push is blocked" if cands else "no push fits the pile"
        return PushDecision(policy=cfg.policy, reason=why, considered=len(cands))
    best = max(ok, key=lambda k: (policy_key(scene, cands[k], preds[k], cfg.policy), -draw[k]))
    reason = f"{cfg.policy}: best of {len(ok)} unblocked pushes ({len(cands)} considered)"
    return chosen_push(scene, cands[best], preds[best], cfg.policy, reason, len(cands))


def chosen_push(
    scene: Scene, c: PushCandidate, p: PushPrediction, policy: str, reason: str, considered: int
) -> PushDecision:
    """The PushDecision of candidate c with its prediction p, chosen by `policy` for `reason`
    among `considered` candidates."""
    before = graspable_regions(scene, regions_of_interest(scene, frozenset(p.moved)))
    return PushDecision(
        policy=policy,
        reason=reason,
        region_index=c.region_index,
        bag_name=scene.names[c.region_index],
        centroid_W=centroid_xy(scene, c.region_index),
        p_W_start=c.p_W_start,
        direction=c.direction,
        distance=c.distance,
        standoff=c.standoff,
        displacement=p.displacement,
        shortened=p.shortened,
        moved=p.moved,
        graspable_before=before,
        graspable=p.graspable,
        free_space=p.free_space,
        considered=considered,
    )


# ---------------------------------------------------------------------------------------------
# Afterwards


def region_centroid_xy(region: Region, grid: TableGrid) -> np.ndarray | None:
    """The centroid of a region's footprint on the grid (as centroid_xy of a Scene's region),
    W's xy, m; None when it has no point on the grid."""
    occ = reduce_to_image(region.points, grid)
    ii, jj = np.nonzero(occ)
    return grid.to_world_xy(ii.mean(), jj.mean()) if len(ii) else None


def measured_displacement(
    push: PushDecision, seg: Segmentation, grid: TableGrid, max_miss: float = 0.08
) -> np.ndarray | None:
    """The pushed region's displacement in W's xy (m, (2,)) as the next image shows it: the
    region of the push's bag name (any region when the push has none) whose footprint centroid
    lies nearest to where the push was predicted to take it, minus PushDecision.centroid_W;
    None when no such region lies within max_miss of the prediction."""
    if push.centroid_W is None or push.displacement is None:
        return None
    expected = np.asarray(push.centroid_W, float) + np.asarray(push.displacement, float)
    best, best_d = None, max_miss
    for r in seg.regions:
        if push.bag_name is not None and r.color_name != push.bag_name:
            continue
        c = region_centroid_xy(r, grid)
        if c is not None and float(np.hypot(*(c - expected))) <= best_d:
            best, best_d = c, float(np.hypot(*(c - expected)))
    return None if best is None else best - np.asarray(push.centroid_W, float)
