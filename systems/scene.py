"""The Scene every planner works on: per-region occupancy and height images on the TableGrid,
areas and the on-top graph, with each region's VALIDGRASP candidates and VALIDGRASPOBST
answers; the orders of its regions (top_regions, by_area, by_height) and a decision for one
of its regions (region_decision: the grasp, O and the bag's ends).

The on-top graph is read from Segmentation.on_top (perception's TOPADJACENTREGION):
on_top[i] = regions adjacent to region i and lying on top of it. "Region i lies on top of k"
(i in on_top[k]) makes k a support of i: k is not an obstacle to grasping i, and the fingers
stop above k.

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import copy
import dataclasses

import cv2
import numpy as np

from pile_retrieval.models.world import PILE_MARGIN, in_pile_area
from pile_retrieval.systems.camera import in_convex_polygon
from pile_retrieval.systems.grasp_filters import GraspFilterBank
from pile_retrieval.systems.grasping import (
    Grasp,
    GraspCandidates,
    edge_responses,
    grasp_score,
    make_grasp,
    obstacle_weighted_area,
    reaching_grasps,
    reduce_to_height,
    reduce_to_image,
)
from pile_retrieval.systems.plan_types import Exclusions, PlanDecision
from pile_retrieval.systems.region_refinement import principal_axes
from pile_retrieval.systems.segmentation_types import Segmentation

# Scene.least_obstructed: obstacle responses this close to the best count as equally good.
LEAST_OBSTRUCTED_SLACK = 0.05


class Scene:
    """Per-region occupancy and height images on the grid, areas, and the on-top graph.
    Caches each region's VALIDGRASP candidates and VALIDGRASPOBST answers."""

    def __init__(
        self,
        bank: GraspFilterBank,
        occ: list,
        height: list,
        area: list,
        on_top: dict,
        names: list | None = None,
        exclusions: Exclusions | None = None,
        target: int | None = None,
        cut: list | None = None,
        view=None,
        unknown: np.ndarray | None = None,
    ):
        self.bank = bank
        # Height image of what stands above the table that no region explains (a wall; see
        # Segmentation.unexplained), 0 elsewhere: a firm obstacle under every finger and push.
        self.unknown = np.zeros(bank.grid.shape) if unknown is None else unknown
        self.wall = self.unknown > 0  # its occupancy
        # Rigid objects whose whole shape is known (make_solid): region -> height image of its
        # posed model; they do not give way to the fingers of any other region's grasp.
        self.solid: dict = {}
        # Segmentation.view_at (height -> the part of that plane in view), or None.
        self.view = view
        # Regions cut by the image border (Region.cut_by_image_border): what lies beyond is
        # not seen, so no grasp on them can be checked; bags other than the target there are
        # left alone, unless nothing else can be moved (taking_cut).
        self.cut = list(cut) if cut is not None else [False] * len(occ)
        # Whether cut bags are taken all the same (taking_cut: when nothing else moves).
        self.take_cut = False
        self.exclusions = exclusions or Exclusions()
        # The target's region (it may be picked wherever it lies, e.g. near its place after a
        # bad drop); other regions only in the pile area.
        self.target = target
        # Regions whose grasp is centred on another point than their visible centroid: region
        # -> grid pixel (i, j), and the footprint it is the centroid of (the target's estimated
        # full shape, see centre_on).
        self.centres: dict = {}
        self.footprints: dict = {}
        self.occ = occ
        self.height = height
        self.area = [float(a) for a in area]
        n = len(occ)
        self.on_top = {
            i: [int(k) for k in on_top.get(i, []) if int(k) != i and 0 <= int(k) < n]
            for i in range(n)
        }
        self.names = names if names is not None else [None] * n
        # below[i]: the regions i lies on top of, directly or through others (its supports:
        # lower in the pile, never obstacles to grasping i; the fingers stop above them).
        self.below = self._supports()
        self._edge: dict = {}
        self._grasp_memo: dict = {}
        self._find_near()

    def _supports(self) -> dict:
        """{i: the regions i lies on top of, directly or through others} from on_top."""
        n = len(self.occ)
        direct = {i: {k for k in range(n) if i in self.on_top[k]} for i in range(n)}
        below = {}
        for i in range(n):
            seen, stack = set(), list(direct[i])
            while stack:
                k = stack.pop()
                if k != i and k not in seen:
                    seen.add(k)
                    stack.extend(direct[k])
            below[i] = seen
        return below

    def _find_near(self) -> None:
        """_near[i]: the regions whose bounding boxes come within a finger's reach of i's."""
        r, n = self.bank.radius_px, len(self.occ)
        boxes = [self._bbox(o) for o in self.occ]
        self._near = {}
        for i in range(n):
            self._near[i] = frozenset(
                k
                for k in range(n)
                if k != i
                and boxes[i] is not None
                and boxes[k] is not None
                and boxes[k][0] < boxes[i][1] + r
                and boxes[i][0] < boxes[k][1] + r
                and boxes[k][2] < boxes[i][3] + r
                and boxes[i][2] < boxes[k][3] + r
            )

    @staticmethod
    def _bbox(img):
        rows = np.flatnonzero(img.any(axis=1))
        if len(rows) == 0:
            return None
        cols = np.flatnonzero(img.any(axis=0))
        return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1

    def __len__(self) -> int:
        return len(self.occ)

    def taking_cut(self) -> "Scene":
        """This scene with the bags cut by the image border no longer left alone (their grasps
        are checked on the part in view), for when nothing else can be moved; its own caches."""
        out = copy.copy(self)
        out.take_cut = True
        out._edge, out._grasp_memo = {}, {}
        out.centres, out.footprints = dict(self.centres), dict(self.footprints)
        return out

    @classmethod
    def from_segmentation(
        cls, seg: Segmentation, bank: GraspFilterBank, exclusions: Exclusions | None = None
    ) -> "Scene":
        g = bank.grid
        occ = [reduce_to_image(r.points, g) for r in seg.regions]
        height = [reduce_to_height(r.points, g) for r in seg.regions]
        unknown = cv2.dilate(
            reduce_to_height(seg.unexplained, g).astype(np.float32), np.ones((3, 3))
        )
        return cls(
            bank,
            occ,
            height,
            [r.area for r in seg.regions],
            dict(seg.on_top or {}),
            [r.color_name for r in seg.regions],
            exclusions,
            seg.target_index,
            [r.cut_by_image_border for r in seg.regions],
            seg.view_at,
            unknown.astype(float),
        )

    def leave_alone(self, i: int) -> bool:
        """Region i is not to be picked: an excluded object, or a bag other than the target
        cut by the image border or outside the pile area (in the drop bin, or pushed out of
        the arm's reach). The target is tried wherever it lies, even set down off its place at
        the edge of the view: a miss there costs an action, giving up costs the episode."""
        if self.excluded_object(i):
            return True
        if i == self.target or not self.occ[i].any():
            return False
        if self.cut[i] and not self.take_cut:
            return True
        ii, jj = np.nonzero(self.occ[i])
        x, y = self.bank.grid.to_world_xy(ii.mean(), jj.mean())
        return not in_pile_area((x, y), PILE_MARGIN)

    def centre_on(self, i: int, footprint: np.ndarray) -> None:
        """Grasps of region i prefer the centroid of `footprint` (a grid image of the object's
        whole shape) to that of what is visible of it; forgets i's grasps found so far."""
        ii, jj = np.nonzero(footprint)
        if len(ii):
            self.centres[i] = (float(ii.mean()), float(jj.mean()))
            self.footprints[i] = footprint
            self._grasp_memo = {k: v for k, v in self._grasp_memo.items() if k[0] != i}

    def top_height(self, i: int) -> float:
        """Median height of region i's top on the grid (0 for a region with no pixel there)."""
        return float(np.median(self.height[i][self.occ[i]])) if self.occ[i].any() else 0.0

    def complete_out_of_view(self, i: int, footprint: np.ndarray) -> None:
        """Region i is cut by the image's edge: the part of `footprint` (a grid image of its
        estimated whole shape) that lies out of view joins it, at its height, so that its
        grasps may put a finger beyond the edge, over what the estimate says is the object
        (nothing else can be seen there). Forgets the grasps found so far."""
        if self.view is None or not self.occ[i].any():
            return
        z = self.top_height(i)
        poly = self.view(z)
        if poly is None:
            return
        ii, jj = np.nonzero(footprint & ~self.occ[i])
        out = ~in_convex_polygon(self.bank.grid.to_world_xy(ii, jj), poly)
        if not out.any():
            return
        self.occ[i] = self.occ[i].copy()
        self.height[i] = self.height[i].copy()
        self.occ[i][ii[out], jj[out]] = True
        self.height[i][ii[out], jj[out]] = z
        self._edge.clear()
        self._grasp_memo.clear()
        self._find_near()

    def make_solid(self, i: int, points_W: np.ndarray) -> None:
        """Region i is a rigid object whose whole shape is known: its posed model's points
        (W). For every other region's grasps it is what a wall is: the fingers stop above its
        highest point under them (support_height, give_way or not) and it must pass
        VALIDGRASPOBST alone, including what of it the camera did not see (a thin rim lost at
        a depth edge, a handle under a bag). Its own grasps and the on-top graph stay as seen.
        Dilated by a pixel, as the unexplained obstacle is, for the pose's error. Forgets the
        grasps found so far."""
        P = np.asarray(points_W, float).reshape(-1, 3)
        if not len(P):
            return
        h = np.maximum(reduce_to_height(P, self.bank.grid), self.height[i]).astype(np.float32)
        self.solid[i] = cv2.dilate(h, np.ones((3, 3)))
        self._grasp_memo.clear()

    def firm(self, i: int) -> np.ndarray:
        """Height image (a new array) of what does not give way to region i's fingers: the
        unexplained obstacle and the rigid objects other than i (make_solid); > 0 where it
        stands."""
        out = self.unknown.copy()
        for k, h in self.solid.items():
            if k != i:
                np.maximum(out, h, out=out)
        return out

    def excluded_object(self, i: int) -> bool:
        """Region i holds a point of an excluded object."""
        g = self.bank.grid
        for x, y in self.exclusions.objects:
            r, c = g.to_pixel(np.array([[x, y, 0.0]]))
            if g.inside(r, c)[0] and self.occ[i][r[0], c[0]]:
                return True
        return False

    def _allowed(self, cand: GraspCandidates) -> GraspCandidates:
        """The candidates that are not near an excluded grasp."""
        if not self.exclusions.grasps or not len(cand):
            return cand
        xy = self.bank.grid.to_world_xy(cand.i, cand.j)
        theta = self.bank.poses[cand.pose, 0]
        keep = ~self.exclusions.near_grasp(xy[:, 0], xy[:, 1], theta)
        return cand.take(np.flatnonzero(keep))

    def union(self, indices) -> np.ndarray:
        out = np.zeros(self.bank.grid.shape, dtype=bool)
        for k in indices:
            out |= self.occ[k]
        return out

    def obstacles(self, indices) -> np.ndarray:
        """Occupancy of the regions `indices` and of the unexplained obstacle (a wall)."""
        return self.union(indices) | self.wall

    def obstacle_set(self, i: int, removed=frozenset()) -> frozenset:
        """Regions that are obstacles to grasping i: the others near it, minus its supports
        and the removed ones."""
        return frozenset(self._near[i] - self.below[i] - set(removed))

    def support_height(self, i: int, removed=frozenset(), give_way: bool = False) -> np.ndarray:
        """What the fingers stop above, as a height image: the highest observed surface of
        every other region (the table, z = 0, elsewhere). The fingers follow the depth image,
        not the on-top graph, so a pick never reaches under its object into a bag below it
        that perception did not find to be a support. With `give_way`, only i's supports
        (below[i]): the other neighbours are pushed aside by the fingers. The unexplained
        obstacle (a wall) and a rigid object (make_solid) never give way."""
        out = self.firm(i)
        others = self.below[i] if give_way else self._near[i]  # the rest cannot lie under them
        for k in others - set(removed):
            np.maximum(out, self.height[k], out=out)
        return out

    def edge_candidates(self, i: int) -> GraspCandidates:
        """The poses that pass VALIDGRASP on region i and are not excluded (cached); none for
        a region to leave alone."""
        if i not in self._edge:
            cand = edge_responses(self.bank, self.occ[i])[0]
            self._edge[i] = (
                cand.take(np.zeros(0, int)) if self.leave_alone(i) else self._allowed(cand)
            )
        return self._edge[i]

    def graspable(self, i: int, removed=frozenset()) -> Grasp | None:
        """VALIDGRASPOBST(R, i) with the regions in `removed` gone: the best valid grasp of
        region i, or None."""
        return self._cached_grasp(i, removed, self.bank.config.grasp_obst_th)

    def least_obstructed(self, i: int, removed=frozenset(), give_way: bool = False) -> Grasp | None:
        """The grasp of region i that VALIDGRASPOBST comes closest to accepting when it accepts
        none: VALIDGRASP's poses whose pads reach the object, the highest obstacle response
        (within LEAST_OBSTRUCTED_SLACK of it, the best grasp_score); None without such a pose.
        Bean bags give way, so the fingers may still get in between tight neighbours; with
        `give_way` the pads' reach is measured as if those neighbours were pushed aside
        (support_height), not stood on."""
        return self._cached_grasp(i, removed, None, give_way)

    def _cached_grasp(
        self, i: int, removed, obst_th: float | None, give_way: bool = False
    ) -> Grasp | None:
        """_best_grasp, memoised on what it depends on: i, the neighbours still there, the
        obstacle threshold and give_way (centre_on and complete_out_of_view forget entries)."""
        key = (i, frozenset(self._near[i] - set(removed)), obst_th, give_way)
        if key not in self._grasp_memo:
            self._grasp_memo[key] = self._best_grasp(i, removed, obst_th, give_way)
        return self._grasp_memo[key]

    def _best_grasp(
        self, i: int, removed, obst_th: float | None, give_way: bool = False
    ) -> Grasp | None:
        support = self.support_height(i, removed, give_way)
        chosen = self._choose(i, self.obstacles(self.obstacle_set(i, removed)), support, obst_th)
        if chosen is None:
            return None
        cand, k, contact = chosen
        return make_grasp(self.bank, cand, k, self.height[i], support, contact)

    def _choose(
        self, i: int, obstacle_img: np.ndarray, support: np.ndarray, obst_th: float | None
    ) -> tuple | None:
        """(region i's VALIDGRASP candidates with their obstacle responses against
        obstacle_img, the index of the best, its pad contact): the best by grasp_score of the
        poses whose obstacle response is >= obst_th (None: within LEAST_OBSTRUCTED_SLACK of
        the highest) and whose pads reach min_pad_contact with the fingers stopping over
        `support` (a height image), the firm ones (reaching_grasps) if any; None if none. The
        unexplained obstacle (a wall) alone must pass VALIDGRASPOBST, even when the regions
        need not: bags give way, a wall does not."""
        cand = self.edge_candidates(i)
        if not len(cand):
            return None
        a = obstacle_weighted_area(self.bank, obstacle_img, cand)
        cand = GraspCandidates(
            cand.pose,
            cand.i,
            cand.j,
            cand.edge,
            np.clip(1.0 - a / self.bank.finger_area_px, 0.0, 1.0),
        )
        ok = np.arange(len(cand)) if obst_th is None else np.flatnonzero(cand.obst >= obst_th)
        firm_occ = self.firm(i) > 0
        if len(ok) and firm_occ.any():  # a wall, a rigid object: VALIDGRASPOBST on it alone
            wall = obstacle_weighted_area(self.bank, firm_occ, cand.take(ok))
            ok = ok[1.0 - wall / self.bank.finger_area_px >= self.bank.config.grasp_obst_th]
        contact = np.zeros(len(cand))
        if len(ok):
            contact[ok], reach, firm = reaching_grasps(
                self.bank, cand.take(ok), self.height[i], support
            )
            ok, firm = ok[reach], firm[reach]
            if firm.any():
                ok = ok[firm]
        if obst_th is None and len(ok):
            ok = ok[cand.obst[ok] >= cand.obst[ok].max() - LEAST_OBSTRUCTED_SLACK]
        if not len(ok):
            return None
        k = ok[np.argmax(grasp_score(self.bank, self.occ[i], cand.take(ok), self.centres.get(i)))]
        return cand, int(k), float(contact[k])

    def yielding(self, i: int, removed=frozenset()) -> Grasp | None:
        """A yielding grasp of region i, for when graspable(i, removed) has none: bean bags give
        way, so a finger may press GraspConfig.yield_depth into a soft neighbour beside i.
        The best pose that passes VALIDGRASP and VALIDGRASPOBST with only the regions lying on
        i (regions_above) counted as obstacles, the fingertips stopping at the highest of
        tip_clearance above i's supports (below[i]) and the table, yield_depth below the
        highest neighbour top under the fingers, and max_pad_depth below i's top; its pads
        reach min_pad_contact at both edges (firm ones preferred). Grasp.yielding: how far
        the tips go below that neighbour top. None when i is to be left alone, yield_depth is
        0, graspable has a grasp, or no pose passes. Memoised like graspable."""
        key = (i, frozenset(self._near[i] - set(removed)), "yielding")
        if key not in self._grasp_memo:
            self._grasp_memo[key] = self._yielding_grasp(i, removed)
        return self._grasp_memo[key]

    def _yielding_grasp(self, i: int, removed) -> Grasp | None:
        cfg, bank = self.bank.config, self.bank
        if cfg.yield_depth <= 0 or self.leave_alone(i) or self.graspable(i, removed) is not None:
            return None
        obstacles = self.obstacle_set(i, removed)
        above = obstacles & (regions_above(self, [i]) - {i})
        # Firm: i's supports and what lies on i (the fingers stop tip_clearance above them);
        # soft: the neighbours beside i (the fingers may stop yield_depth below their tops).
        firm = self.support_height(i, removed, give_way=True)
        soft = np.zeros(bank.grid.shape)
        for k in above:
            np.maximum(firm, self.height[k], out=firm)
        for k in obstacles - above:
            np.maximum(soft, self.height[k], out=soft)
        # fingertip_heights stops the tips tip_clearance above this image's highest point
        # under the fingers: yield_depth below a soft top.
        support = np.maximum(firm, np.clip(soft - cfg.yield_depth - cfg.tip_clearance, 0, None))
        chosen = self._choose(i, self.obstacles(above), support, cfg.grasp_obst_th)
        if chosen is None:
            return None
        cand, k, contact = chosen
        g = make_grasp(bank, cand, k, self.height[i], support, contact)
        one = cand.take(np.array([k]))
        z_firm, z_soft = (
            float(bank.max_at(img, bank.finger_masks, one.pose, one.i, one.j)[0])
            for img in (firm, soft)
        )
        z_tip = float(g.X_WG.translation()[2]) - bank.gripper.tip_offset
        # The pads must close below the bag's mid-height (half-way between its top at its
        # lower edge and the firm support): pinched above it, a bag with rounded sides slips
        # out of the jaws as it is lifted (measured on lumped bags, tests/systems/test_yielding).
        if z_tip > 0.5 * (z_tip + contact + max(z_firm, 0.0)):
            return None
        return dataclasses.replace(g, z_support=max(z_firm, 0.0), yielding=max(z_soft - z_tip, 0.0))


def top_regions(scene: Scene, exclude=frozenset()) -> list:
    """Regions with nothing on top (on_top[i] empty), not in exclude."""
    return [i for i in range(len(scene)) if not scene.on_top[i] and i not in exclude]


def regions_above(scene: Scene, indices) -> set:
    """The regions in `indices` and every region lying on top of them, transitively."""
    out, stack = set(), list(indices)
    while stack:
        k = stack.pop()
        if k not in out:
            out.add(k)
            stack.extend(scene.on_top[k])
    return out


def by_area(scene: Scene, indices) -> list:
    """REGIONWITHMAXAREA's order: largest area first (ties: lower index)."""
    return sorted(indices, key=lambda i: (-scene.area[i], i))


def by_height(scene: Scene, indices) -> list:
    """Highest first: Scene.top_height (ties: by_area)."""
    return sorted(indices, key=lambda i: (-scene.top_height(i), -scene.area[i], i))


UNSEEN_TARGET_ORDERS = {"area": by_area, "height": by_height}


def reference_point(scene: Scene, i: int, grasp: Grasp | None) -> np.ndarray:
    """O of region i in W: the centroid of its footprint (of its estimated whole shape, when
    the scene has one: Scene.centre_on), z half-way between its top and support."""
    ii, jj = np.nonzero(scene.occ[i])
    xy = scene.bank.grid.to_world_xy(*scene.centres.get(i, (ii.mean(), jj.mean())))
    z = 0.5 * (grasp.z_top + grasp.z_support) if grasp is not None else 0.0
    return np.array([xy[0], xy[1], z])


def bag_ends(scene: Scene, i: int, grasp: Grasp | None) -> np.ndarray | None:
    """PlanDecision.ends_W of region i grasped by `grasp` (footprint: what is seen of it, with
    its estimated whole shape when the scene has one), or None."""
    foot = scene.occ[i] | scene.footprints[i] if i in scene.footprints else scene.occ[i]
    ii, jj = np.nonzero(foot)
    if grasp is None or len(ii) < 3:
        return None
    xy = scene.bank.grid.to_world_xy(ii, jj)
    g = np.array([grasp.x, grasp.y])
    a = principal_axes(xy)[0]  # the long axis
    s = (xy - g) @ a
    lo, hi = float(s.min()), float(s.max())
    far, near = (hi, lo) if hi >= -lo else (lo, hi)
    z = 0.5 * (grasp.z_top + grasp.z_support)
    return np.array([[*(g + far * a), z], [*(g + near * a), z]])


def region_decision(
    planner: str,
    scene: Scene,
    i: int,
    grasp: Grasp | None,
    reason: str,
    target: int | None = None,
    **kw,
) -> PlanDecision:
    """The decision to pick region i with `grasp` (`kw`: further PlanDecision fields)."""
    return PlanDecision(
        planner=planner,
        region_index=i,
        bag_name=scene.names[i],
        grasp=grasp,
        is_target=(target is not None and i == target),
        reason=reason,
        p_WO=reference_point(scene, i, grasp),
        ends_W=bag_ends(scene, i, grasp),
        **kw,
    )


def first_with(candidates, grasp_of) -> tuple:
    """(the first region of `candidates` that grasp_of(region) gives a grasp, that grasp), or
    (None, None)."""
    for i in candidates:
        g = grasp_of(i)
        if g is not None:
            return i, g
    return None, None


def first_graspable(scene: Scene, candidates) -> tuple:
    """(the first of `candidates` with a valid grasp, its grasp), or (None, None)."""
    return first_with(candidates, scene.graspable)
