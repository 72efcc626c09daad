"""Which bag to take next: the Next Best Option planner (paper 000, Algorithm 1, Eq. 1) and the
baseline (Algorithm 6), on the robot's own perception. The oracle, which reads the simulator's
truth, lives in truth/oracle.py and uses the Scene and grasp search of this module.

Pure functions first (on a `Scene`: per-region top-down images on the TableGrid plus the on-top
graph), then the LeafSystems `NextBestOption` and `BaselinePlanner`, which share the ports
    inputs  "segmentation"     (abstract systems.segmentation_types.Segmentation)
            "target_estimate"  (abstract systems.registration.TargetEstimate)
            "exclusions"       (abstract Exclusions: grasps and objects not to try again, from
                                the supervisor; optional)
    output  "decision"         (abstract PlanDecision: the region to pick and its grasp, or none;
                                region, bag, branch, overlaps, *BBox, tree, reason)
and compute on demand (output calc only, no periodic work; the filter bank is built once).
Planners hold no state: the supervisor (systems/supervisor.py) is the state machine that asks
them, and it decides where the picked object goes.

The on-top graph is read from Segmentation.on_top (perception's TOPADJACENTREGION):
on_top[i] = regions adjacent to region i and lying on top of it. "Region i lies on top of k"
(i in on_top[k]) makes k a support of i: k is not an obstacle to grasping i, and the fingers
stop above k.

The NBO tree over that graph is hand-written (no library does it).

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.models.world import PILE_MARGIN, in_pile_area
from pile_retrieval.systems import checks
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.grasping import (Grasp, GraspCandidates, GraspConfig, GraspFilterBank,
                              check_grasp_config,
                              best_bbox, edge_responses, grasp_score, make_grasp,
                              obstacle_weighted_area, reaching_grasps, reduce_to_height,
                              reduce_to_image)
from pile_retrieval.systems.lifetime import weak
from pile_retrieval.systems.camera import in_convex_polygon
from pile_retrieval.systems.region_refinement import principal_axes
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.table_grid import TableGrid


@dataclass
class PlannerConfig:
    grasp: GraspConfig = field(default_factory=GraspConfig)
    # Cap on NBO tree nodes (a region may appear on several branches, never twice on one).
    max_tree_nodes: int = 5000
    # Cap on removal sets the oracle explores.
    max_oracle_states: int = 20000
    # Overlaps (m^2) at or below this count as none.
    min_overlap: float = 1e-6
    # What Eq. 2 minimises over the poses valid on T_e: "area" (the paper: the weighted area of
    # the other regions in the gripper box) or "removals" (the number of regions to take away
    # to clear the box: those overlapping it by more than bbox_region_overlap weighted pixels
    # and all regions on top of them, transitively; ties by area). bbox_region_overlap < 0:
    # (1 - GRASPOBSTTH) x one finger footprint, the most one region may overlap without failing
    # VALIDGRASPOBST by itself.
    bbox_cost: str = "area"
    bbox_region_overlap: float = -1.0
    # Which free top region goes first while the target is not seen (both planners): "area",
    # the largest (REGIONWITHMAXAREA, the paper's Alg. 1 lines 1-3 and Alg. 6), or "height",
    # the one standing highest (median height of its top; ties by area). A target out of sight
    # lies under something, and the higher a bag stands the more lies beneath it: a bag resting
    # on the table hides nothing whole.
    unseen_target_order: str = "height"


@dataclass
class PlanDecision:
    """One planning step's answer: a planner's "decision" output, which the supervisor reads.
    Without a grasp (ok is False) it means there is nothing the planner can pick."""
    # "nbo", "baseline", "oracle" or "scripted".
    planner: str = ""
    # Index of the region to pick in the Segmentation it was planned on (None: unmatched/none).
    region_index: Optional[int] = None
    # Bag name when known: the region's matched color name (unique when colors are unique),
    # or the ground-truth bag for the oracle.
    bag_name: Optional[str] = None
    # True when the chosen region is the target (pick it and place it: the episode ends).
    is_target: bool = False
    # The grasp, checked valid (VALIDGRASPOBST) before the decision is returned.
    grasp: Optional[Grasp] = None
    # Why this region: which rule of the algorithm (and which fallback) chose it.
    reason: str = "not planned"
    # NBO: the branch of the chosen region, region indices from the target (root) outwards.
    branch: list = field(default_factory=list)
    # NBO: every branch, its first graspable region r_i (None: none) and the overlap with *BBox
    # of its part from the root to r_i, best first: [(indices, r_i, m^2), ...].
    branches: list = field(default_factory=list)
    # NBO: overlap of every other region with *BBox (m^2): {region index: m^2}.
    overlaps: dict = field(default_factory=dict)
    # NBO: *BBox (Eq. 2-3) as a Grasp on T_e (pose and footprint corners), or None.
    best_bbox: Optional[Grasp] = None
    # NBO: the tree as (region, parent region or None) pairs in BFS order.
    tree: list = field(default_factory=list)
    # Oracle: names of the bags of a shortest removal sequence (empty: target graspable now).
    removals: list = field(default_factory=list)
    # Oracle: len(removals), or None when no sequence makes the target graspable.
    min_removals: Optional[int] = None

    # Where the camera sees the target: the centroid of its region in W, or None (not seen).
    target_W: Optional[np.ndarray] = None
    # NBO: the method of the target estimate T_e it used (TargetEstimate.method), or None.
    estimate_method: Optional[str] = None
    # Wall time of planning (scene, grasp search, tree, and the target estimate when NBO
    # needs one), ms; the segmentation is timed on its own (Segmentation.elapsed_ms).
    elapsed_ms: float = 0.0

    # Reference point O of the chosen object in W (grid centroid of its footprint, half-way
    # between its top and its support): the supervisor places it (PickRequest.p_GO).
    p_WO: Optional[np.ndarray] = None
    # The chosen bag's two ends on its long axis (of its footprint) through the grasp, in W,
    # (2, 3): the farther from the grasp first. Held off its middle, a bag hangs by its far end;
    # the supervisor has the target laid down from it (PickRequest.ends_G). None: unknown.
    ends_W: Optional[np.ndarray] = None
    # An object target: how high O lies above the object's lowest point as it is held (the
    # supervisor sets it down there, whatever the place's z), m; None for a bag.
    place_height: Optional[float] = None
    # nbo-task: the task, the threshold of m_suit, and the candidates ranked (TaskCandidate
    # of systems/task_grasping.py, most suitable first) the choice was made among.
    task: Optional[str] = None
    suit_threshold: Optional[float] = None
    task_candidates: list = field(default_factory=list)
    # nbo-task: the target's grasp (chosen, or *BBox when others must go first) as a
    # TaskCandidate, and whether it is task-suitable.
    task_grasp: Optional[object] = None

    @property
    def ok(self) -> bool:
        return self.grasp is not None

    @property
    def what(self) -> str:
        """What is picked, for logs: the bag name the planner believes, else the region."""
        return self.bag_name or (f"region {self.region_index}"
                                 if self.region_index is not None else "")

    def to_info(self) -> dict:
        """JSON-ready summary (pick_and_place.Decision.info)."""
        def r(v, n=4):
            return None if v is None else round(float(v), n)
        g, b = self.grasp, self.best_bbox
        return {
            "planner": self.planner, "region": self.region_index, "bag": self.bag_name,
            "is_target": self.is_target, "reason": self.reason,
            "grasp": None if g is None else {
                "x": r(g.x), "y": r(g.y), "theta_deg": r(np.degrees(g.theta), 1),
                "width": r(g.width), "object_width": r(g.object_width),
                "response": r(g.response, 3), "obstacle_response": r(g.obstacle_response, 3),
                "xyz": [r(v) for v in g.X_WG.translation()], "z_top": r(g.z_top),
                "z_support": r(g.z_support), "pad_contact": r(g.pad_contact)},
            "best_bbox": None if b is None else {
                "x": r(b.x), "y": r(b.y), "theta_deg": r(np.degrees(b.theta), 1),
                "object_width": r(b.object_width), "response": r(b.response, 3),
                "corners": [[r(v) for v in c] for c in b.corners_W]},
            "branch": [int(k) for k in self.branch],
            "branches": [{"branch": [int(k) for k in br], "first_graspable": ri,
                          "overlap_cm2": r(ov * 1e4, 3)} for br, ri, ov in self.branches],
            "overlaps_cm2": {str(k): r(v * 1e4, 3) for k, v in self.overlaps.items()},
            "tree": [[int(a), None if p is None else int(p)] for a, p in self.tree],
            "removals": list(self.removals), "min_removals": self.min_removals,
            "estimate_method": self.estimate_method, "plan_ms": round(self.elapsed_ms, 1),
            "target_seen_at": None if self.target_W is None else [r(v) for v in self.target_W],
            "task": None if self.task is None else {
                "task": self.task, "suit_threshold": r(self.suit_threshold),
                "candidates": len(self.task_candidates),
                "valid": sum(c.valid for c in self.task_candidates),
                "suitable": sum(c.suitable for c in self.task_candidates),
                "valid_and_suitable": sum(c.valid and c.suitable for c in self.task_candidates),
                "grasp": None if self.task_grasp is None else {
                    "m_suit": r(self.task_grasp.m_suit), "suitable": self.task_grasp.suitable,
                    "obstacle_points": self.task_grasp.n_obstacle_points,
                    "xyz": [r(v) for v in self.task_grasp.X_WG[:3, 3]],
                    "approach": [r(v, 3) for v in self.task_grasp.X_WG[:3, 2]]}},
        }


@dataclass
class Exclusion:
    """A grasp not to propose again (it was unreachable or failed): G's position in W, m, and
    its closing angle from W's x, rad (a parallel-jaw grasp and its 180-degree twin are one)."""
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0
    # Why: "unreachable", "missed" or "slipped".
    reason: str = ""


@dataclass
class Exclusions:
    """What the supervisor tells the planners not to try again (their "exclusions" input)."""
    # Grasps: no pose within EXCLUSION_RADIUS and EXCLUSION_ANGLE of one is valid.
    grasps: list = field(default_factory=list)
    # Objects, by a point of theirs in W (x, y), m: the region whose footprint holds the point
    # is not picked (it stays an obstacle and a support).
    objects: list = field(default_factory=list)


# How close a pose must be to an excluded grasp to be excluded with it: m, rad.
EXCLUSION_RADIUS = 0.02
EXCLUSION_ANGLE = float(np.radians(20.0))
# Scene.least_obstructed: obstacle responses this close to the best count as equally good.
LEAST_OBSTRUCTED_SLACK = 0.05


# ------------------------------------------------------------------------------------------
# Scene: the images every planner works on


class Scene:
    """Per-region occupancy and height images on the grid, areas, and the on-top graph.
    Caches each region's VALIDGRASP candidates and VALIDGRASPOBST answers."""

    def __init__(self, bank: GraspFilterBank, occ: list, height: list, area: list,
                 on_top: dict, names: Optional[list] = None,
                 exclusions: Optional[Exclusions] = None, target: Optional[int] = None,
                 cut: Optional[list] = None, view=None):
        self.bank = bank
        # Segmentation.view_at (height -> the part of that plane in view), or None.
        self.view = view
        # Regions cut by the image border (Region.cut_by_image_border): what lies beyond is
        # not seen, so no grasp on them can be checked; bags other than the target there are
        # left alone.
        self.cut = list(cut) if cut is not None else [False] * len(occ)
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
        self.on_top = {i: [int(k) for k in on_top.get(i, []) if int(k) != i and 0 <= int(k) < n]
                       for i in range(n)}
        self.names = names if names is not None else [None] * n
        # below[i]: the regions i lies on top of, directly or through others (its supports:
        # lower in the pile, never obstacles to grasping i; the fingers stop above them).
        direct = {i: {k for k in range(n) if i in self.on_top[k]} for i in range(n)}
        self.below = {}
        for i in range(n):
            seen, stack = set(), list(direct[i])
            while stack:
                k = stack.pop()
                if k != i and k not in seen:
                    seen.add(k)
                    stack.extend(direct[k])
            self.below[i] = seen
        self._edge: dict = {}
        self._grasp_memo: dict = {}
        self._find_near()

    def _find_near(self) -> None:
        """_near[i]: the regions whose bounding boxes come within a finger's reach of i's."""
        r, n = self.bank.radius_px, len(self.occ)
        boxes = [self._bbox(o) for o in self.occ]
        self._near = {}
        for i in range(n):
            self._near[i] = frozenset(
                k for k in range(n) if k != i and boxes[i] is not None and boxes[k] is not None
                and boxes[k][0] < boxes[i][1] + r and boxes[i][0] < boxes[k][1] + r
                and boxes[k][2] < boxes[i][3] + r and boxes[i][2] < boxes[k][3] + r)

    @staticmethod
    def _bbox(img):
        rows = np.flatnonzero(img.any(axis=1))
        if len(rows) == 0:
            return None
        cols = np.flatnonzero(img.any(axis=0))
        return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1

    def __len__(self) -> int:
        return len(self.occ)

    @classmethod
    def from_segmentation(cls, seg: Segmentation, bank: GraspFilterBank,
                          exclusions: Optional[Exclusions] = None) -> "Scene":
        g = bank.grid
        occ = [reduce_to_image(r.points, g) for r in seg.regions]
        height = [reduce_to_height(r.points, g) for r in seg.regions]
        return cls(bank, occ, height, [r.area for r in seg.regions], dict(seg.on_top or {}),
                   [r.color_name for r in seg.regions], exclusions, seg.target_index,
                   [r.cut_by_image_border for r in seg.regions], seg.view_at)

    def leave_alone(self, i: int) -> bool:
        """Region i is not to be picked: an excluded object, or a bag other than the target
        cut by the image border or outside the pile area (in the drop bin, or pushed out of
        the arm's reach). The target is tried wherever it lies, even set down off its place at
        the edge of the view: a miss there costs an action, giving up costs the episode."""
        if self.excluded_object(i):
            return True
        if i == self.target or not self.occ[i].any():
            return False
        if self.cut[i]:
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
        keep = np.ones(len(cand), bool)
        for e in self.exclusions.grasps:
            d_ang = np.abs((theta - e.theta + np.pi / 2) % np.pi - np.pi / 2)
            near = np.hypot(xy[:, 0] - e.x, xy[:, 1] - e.y) < EXCLUSION_RADIUS
            keep &= ~(near & (d_ang < EXCLUSION_ANGLE))
        return cand.take(np.flatnonzero(keep))

    def union(self, indices) -> np.ndarray:
        out = np.zeros(self.bank.grid.shape, dtype=bool)
        for k in indices:
            out |= self.occ[k]
        return out

    def obstacle_set(self, i: int, removed=frozenset()) -> frozenset:
        """Regions that are obstacles to grasping i: the others near it, minus its supports
        and the removed ones."""
        return frozenset(self._near[i] - self.below[i] - set(removed))

    def support_height(self, i: int, removed=frozenset(), give_way: bool = False) -> np.ndarray:
        """What the fingers stop above, as a height image: the highest observed surface of
        every other region (the table, z = 0, elsewhere). The fingers follow the depth image,
        not the on-top graph, so a pick never reaches under its object into a bag below it
        that perception did not find to be a support. With `give_way`, only i's supports
        (below[i]): the other neighbours are pushed aside by the fingers."""
        out = np.zeros(self.bank.grid.shape)
        others = self.below[i] if give_way else self._near[i]  # the rest cannot lie under them
        for k in others - set(removed):
            np.maximum(out, self.height[k], out=out)
        return out

    def edge_candidates(self, i: int) -> GraspCandidates:
        """The poses that pass VALIDGRASP on region i and are not excluded (cached); none for
        a region to leave alone."""
        if i not in self._edge:
            cand = edge_responses(self.bank, self.occ[i])[0]
            self._edge[i] = cand.take(np.zeros(0, int)) if self.leave_alone(i) \
                else self._allowed(cand)
        return self._edge[i]

    def graspable(self, i: int, removed=frozenset()) -> Optional[Grasp]:
        """VALIDGRASPOBST(R, i) with the regions in `removed` gone: the best valid grasp of
        region i, or None."""
        return self._cached_grasp(i, removed, self.bank.config.grasp_obst_th)

    def least_obstructed(self, i: int, removed=frozenset(),
                         give_way: bool = False) -> Optional[Grasp]:
        """The grasp of region i that VALIDGRASPOBST comes closest to accepting when it accepts
        none: VALIDGRASP's poses whose pads reach the object, the highest obstacle response
        (within LEAST_OBSTRUCTED_SLACK of it, the best grasp_score); None without such a pose.
        Bean bags give way, so the fingers may still get in between tight neighbours; with
        `give_way` the pads' reach is measured as if those neighbours were pushed aside
        (support_height), not stood on."""
        return self._cached_grasp(i, removed, None, give_way)

    def _cached_grasp(self, i: int, removed, obst_th: Optional[float],
                      give_way: bool = False) -> Optional[Grasp]:
        """_best_grasp, memoised on what it depends on: i, the neighbours still there, the
        obstacle threshold and give_way (centre_on and complete_out_of_view forget entries)."""
        key = (i, frozenset(self._near[i] - set(removed)), obst_th, give_way)
        if key not in self._grasp_memo:
            self._grasp_memo[key] = self._best_grasp(i, removed, obst_th, give_way)
        return self._grasp_memo[key]

    def _best_grasp(self, i: int, removed, obst_th: Optional[float],
                    give_way: bool = False) -> Optional[Grasp]:
        cand = self.edge_candidates(i)
        if not len(cand):
            return None
        a = obstacle_weighted_area(self.bank, self.union(self.obstacle_set(i, removed)), cand)
        cand = GraspCandidates(cand.pose, cand.i, cand.j, cand.edge,
                               np.clip(1.0 - a / self.bank.finger_area_px, 0.0, 1.0))
        support = self.support_height(i, removed, give_way)
        ok = np.arange(len(cand)) if obst_th is None else np.flatnonzero(cand.obst >= obst_th)
        contact = np.zeros(len(cand))
        if len(ok):
            contact[ok], reach, firm = reaching_grasps(self.bank, cand.take(ok), self.height[i],
                                                       support)
            ok, firm = ok[reach], firm[reach]
            if firm.any():
                ok = ok[firm]
        if obst_th is None and len(ok):
            ok = ok[cand.obst[ok] >= cand.obst[ok].max() - LEAST_OBSTRUCTED_SLACK]
        if not len(ok):
            return None
        k = ok[np.argmax(grasp_score(self.bank, self.occ[i], cand.take(ok), self.centres.get(i)))]
        return make_grasp(self.bank, cand, int(k), self.height[i], support, contact[k])


# ------------------------------------------------------------------------------------------
# Routines of Algorithms 1 and 6


def top_regions(scene: Scene, exclude=frozenset()) -> list:
    """Regions with nothing on top (on_top[i] empty), not in exclude."""
    return [i for i in range(len(scene)) if not scene.on_top[i] and i not in exclude]


def by_area(scene: Scene, indices) -> list:
    """REGIONWITHMAXAREA's order: largest area first (ties: lower index)."""
    return sorted(indices, key=lambda i: (-scene.area[i], i))


def by_height(scene: Scene, indices) -> list:
    """Highest first: Scene.top_height (ties: by_area)."""
    return sorted(indices, key=lambda i: (-scene.top_height(i), -scene.area[i], i))


UNSEEN_TARGET_ORDERS = {"area": by_area, "height": by_height}


@dataclass
class TreeNode:
    region: int
    parent: Optional[int]  # index into the node list, None for the root
    depth: int


def build_tree(graph: dict, root: int, max_nodes: int = 5000) -> list:
    """The NBO tree rooted at `root` (Alg. 1 lines 9-16): BFS; a node's children are the regions
    on top of its region, except those already on its path to the root (no cycles). Returns the
    nodes in BFS order; nodes[0] is the root."""
    nodes = [TreeNode(root, None, 0)]
    queue = deque([0])
    while queue and len(nodes) < max_nodes:
        n = queue.popleft()
        path = set(branch_of(nodes, n))
        for k in graph.get(nodes[n].region, []):
            if k in path:
                continue
            nodes.append(TreeNode(int(k), n, nodes[n].depth + 1))
            queue.append(len(nodes) - 1)
            if len(nodes) >= max_nodes:
                break
    return nodes


def branch_of(nodes: list, n: int) -> list:
    """Region indices from the root to node n."""
    out = []
    while n is not None:
        out.append(nodes[n].region)
        n = nodes[n].parent
    return out[::-1]


def branches(nodes: list) -> list:
    """Root-to-leaf region paths b_j."""
    has_child = {nd.parent for nd in nodes if nd.parent is not None}
    return [branch_of(nodes, n) for n in range(len(nodes)) if n not in has_child]


def reference_point(scene: Scene, i: int, grasp: Optional[Grasp]) -> np.ndarray:
    """O of region i in W: the centroid of its footprint (of its estimated whole shape, when
    the scene has one: Scene.centre_on), z half-way between its top and support."""
    ii, jj = np.nonzero(scene.occ[i])
    xy = scene.bank.grid.to_world_xy(*scene.centres.get(i, (ii.mean(), jj.mean())))
    z = 0.5 * (grasp.z_top + grasp.z_support) if grasp is not None else 0.0
    return np.array([xy[0], xy[1], z])


def bag_ends(scene: Scene, i: int, grasp: Optional[Grasp]) -> Optional[np.ndarray]:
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


def _decision(planner, scene, i, grasp, reason, target=None, **kw) -> PlanDecision:
    return PlanDecision(planner=planner, region_index=i, bag_name=scene.names[i], grasp=grasp,
                        is_target=(target is not None and i == target), reason=reason,
                        p_WO=reference_point(scene, i, grasp), ends_W=bag_ends(scene, i, grasp),
                        **kw)


def _first_graspable(scene, candidates):
    for i in candidates:
        g = scene.graspable(i)
        if g is not None:
            return i, g
    return None, None


def pick_for_unseen_target(planner, scene, config: PlannerConfig, **kw) -> PlanDecision:
    """The target is not seen: the first graspable free top region in the order
    PlannerConfig.unseen_target_order names (then _pick_top's fallbacks)."""
    what = "largest" if config.unseen_target_order == "area" else "highest"
    return _pick_top(planner, scene, None, f"target not seen: {what} region with nothing on top",
                     UNSEEN_TARGET_ORDERS[config.unseen_target_order], **kw)


def _pick_top(planner, scene, target, reason, order=by_area, **kw) -> PlanDecision:
    """REGIONWITHMAXAREA over the free top regions (or another `order` of them: by_height),
    checked graspable; fallback: the next top region in that order, then any other graspable
    region by area."""
    tops = order(scene, top_regions(scene, exclude={target}))
    i, g = _first_graspable(scene, tops)
    if i is not None:
        skipped = [scene.names[k] or k for k in tops[:tops.index(i)]]
        note = f" (larger top regions {skipped} not graspable)" if skipped else ""
        return _decision(planner, scene, i, g, reason + note, target, **kw)
    rest = by_area(scene, [k for k in range(len(scene)) if k not in tops and k != target])
    i, g = _first_graspable(scene, rest)
    if i is not None:
        return _decision(planner, scene, i, g,
                         reason + "; fallback: no top region graspable, largest graspable region",
                         target, **kw)
    # No region has a valid grasp (tight neighbours everywhere): rather than give up, the least
    # obstructed grasp of the target when nothing lies on it, else of the largest free top
    # region, else of any region. A miss or slip excludes it and the planner chooses again.
    free_target = [target] if target is not None and not scene.on_top[target] else []
    others = [target] if target is not None and not free_target else []
    for i in free_target + tops + rest + others:
        g = scene.least_obstructed(i)
        if g is not None:
            return _decision(planner, scene, i, g, reason + "; no region has a valid grasp: "
                             f"the least obstructed grasp of region {i} (obstacle response "
                             f"{g.obstacle_response:.2f})", target, **kw)
    return PlanDecision(planner=planner, reason=reason + "; no region has a valid grasp", **kw)


def target_image(scene: Scene, target: int, te: Optional[TargetEstimate]) -> np.ndarray:
    """T_e on the grid: the estimate's footprint (or its points' occupancy) joined with the
    observed target region (without an estimate T_e is the region itself)."""
    img = scene.occ[target].copy()
    if te is not None:
        if te.footprint is not None and te.footprint.shape == img.shape:
            img |= te.footprint.astype(bool)
        elif te.points is not None and len(te.points):
            img |= reduce_to_image(te.points, scene.bank.grid)
    return img


def regions_above(scene: Scene, indices) -> set:
    """The regions in `indices` and every region lying on top of them, transitively."""
    out, stack = set(), list(indices)
    while stack:
        k = stack.pop()
        if k not in out:
            out.add(k)
            stack.extend(scene.on_top[k])
    return out


def best_bbox_by_removals(scene: Scene, target: int, te_img: np.ndarray, others: list,
                          config: PlannerConfig) -> Optional[GraspCandidates]:
    """*BBox with bbox_cost "removals": among the poses valid on T_e, the one whose clearing
    takes the fewest removals (see PlannerConfig.bbox_cost), then the least weighted area,
    then the highest edge response. Returns a 1-row GraspCandidates (obst = its obstacle
    response) or None."""
    bank = scene.bank
    cand, _ = edge_responses(bank, te_img)
    if len(cand) == 0:
        return None
    near = [k for k in others if k in scene._near[target]]
    if near:
        per = np.stack([bank.correlate_at(scene.occ[k], bank.obst_filters, cand.pose, cand.i,
                                          cand.j) for k in near], axis=1)
    else:
        per = np.zeros((len(cand), 0))
    area = np.clip(per, 0, None).sum(axis=1)
    th = config.bbox_region_overlap
    if th < 0:
        th = (1.0 - bank.config.grasp_obst_th) * bank.finger_area_px
    hit = per > th
    # One cost per distinct set of overlapped regions (few), spread back to the poses.
    patterns, inverse = np.unique(hit, axis=0, return_inverse=True)
    pattern_cost = np.array([len(regions_above(scene, [near[c] for c in np.flatnonzero(h)])
                                 - {target}) for h in patterns], dtype=float)
    cost = pattern_cost[inverse.ravel()]
    k = np.lexsort((-cand.edge, np.round(area, 6), cost))[0]
    best = cand.take(np.array([k]))
    best.obst = np.clip(1.0 - area[[k]] / bank.finger_area_px, 0.0, 1.0)
    return best


BBOX_COSTS = ("area", "removals")


def check_planner_config(config: PlannerConfig, gripper: GripperGeometry) -> None:
    """Raises systems.checks.ConfigError naming the first bad field (relative to
    PlannerConfig); the grasp filters are checked against the gripper they are drawn from."""
    checks.choice(config, "bbox_cost", BBOX_COSTS)
    checks.choice(config, "unseen_target_order", tuple(UNSEEN_TARGET_ORDERS))
    for name in ("max_tree_nodes", "max_oracle_states"):
        checks.require(getattr(config, name) >= 1, name, getattr(config, name), "an integer >= 1")
    try:
        check_grasp_config(config.grasp, gripper)
    except ConfigError as e:
        raise e.within("grasp") from None


def nbo_plan(scene: Scene, target: Optional[int], te: Optional[TargetEstimate] = None,
             config: PlannerConfig = PlannerConfig()) -> PlanDecision:
    """Algorithm 1 with Eq. 1-3. Every returned region has a valid grasp (VALIDGRASPOBST):

    1. target not seen: the first graspable region with nothing on top, in the order
       PlannerConfig.unseen_target_order names (REGIONWITHMAXAREA with "area", the paper's;
       the highest first with "height"); then the largest graspable region of any kind;
    2. target seen and graspable: the target;
    3. else T_e (the estimate joined with the visible target; the visible target alone without
       an estimate), *BBox (Eq. 2-3; PlannerConfig.bbox_cost), the tree rooted at the target
       over Segmentation.on_top, and Eq. 1: the branch whose part from the root to its first
       graspable region overlaps *BBox most; that region is the answer. Branches without a
       graspable region are skipped, so the next best branch answers.
       Fallbacks, in order: a graspable region outside the tree that overlaps *BBox (largest
       overlap); the graspable region that blocks most grasps of the target and the tree's
       regions (`blockers`: what VALIDGRASPOBST's obstacle filter finds in their way); rule 1
       (largest graspable free top region, the target excluded). Without any pose valid on
       T_e, overlaps are measured on T_e itself instead of *BBox.
    Without any graspable region, the least obstructed grasp (Scene.least_obstructed: the
    free target's, then the largest free top region's, then any region's); without even that,
    the PlanDecision has no grasp ("give_up")."""
    P = "nbo"
    if target is None:
        return pick_for_unseen_target(P, scene, config)
    # T_e on the grid (the region itself without an estimate). Completing a cut target adds
    # only part of the estimate's footprint to its region, so T_e stays the same.
    te_img = target_image(scene, target, te)
    if te is not None:  # grasp the target near the centre of its estimated whole shape
        if scene.cut[target]:
            scene.complete_out_of_view(target, te_img)
        scene.centre_on(target, te_img)
    g = scene.graspable(target)
    if g is not None:
        return _decision(P, scene, target, g, "target seen and graspable", target,
                         estimate_method=None if te is None else te.method)
    bank = scene.bank
    others = [k for k in range(len(scene)) if k != target and k not in scene.below[target]]
    if config.bbox_cost == "removals":
        star = best_bbox_by_removals(scene, target, te_img, others, config)
    else:
        star, _ = best_bbox(bank, te_img, scene.union(others))
    if star is not None:
        p, si, sj = int(star.pose[0]), int(star.i[0]), int(star.j[0])
        weight = bank.place(bank.obst_filters[p], si, sj)
        star_grasp = make_grasp(bank, star, 0, scene.height[target],
                                scene.support_height(target))
        measure = "*BBox"
    else:  # no pose is valid even on T_e: measure what covers T_e instead
        weight = te_img.astype(float)
        star_grasp = None
        measure = "T_e (no valid grasp on T_e)"
    return choose_by_tree(P, scene, target, weight, star_grasp, measure, others, config,
                          estimate_method=None if te is None else te.method)


def choose_by_tree(P: str, scene: Scene, target: int, weight: np.ndarray,
                   star_grasp: Optional[Grasp], measure: str, others: list,
                   config: PlannerConfig, **extra) -> PlanDecision:
    """Rule 3 of nbo_plan from *BBox on: `weight` is *BBox's weight image on the grid (what
    Eq. 1 overlaps are measured with), `measure` names it in the reasons, `others` are the
    regions that may overlap it; the tree, Eq. 1 and the fallbacks. `extra` goes into the
    PlanDecision."""
    res2 = scene.bank.grid.resolution ** 2
    overlaps = {k: float((weight * scene.occ[k]).sum() * res2) for k in others}
    nodes = build_tree(scene.on_top, target, config.max_tree_nodes)
    tree = [(nd.region, None if nd.parent is None else nodes[nd.parent].region) for nd in nodes]
    # Eq. 1. For each branch b_j (root-to-leaf path), r_i is its first graspable region from
    # the root; the branch is scored by the overlap with *BBox of its part from the root to
    # r_i: what removing r_i starts to uncover (the regions between the root and r_i become
    # removable in turn; those beyond r_i rest on it and are not cleared by removing it).
    ranked = []
    for b in branches(nodes):
        r_i = next((k for k in b[1:] if scene.graspable(k) is not None), None)
        part = b[1:b.index(r_i) + 1] if r_i is not None else b[1:]
        ov = float((weight * scene.union(part)).sum() * res2) if part else 0.0
        ranked.append((b, r_i, ov))
    ranked.sort(key=lambda e: (e[1] is None, -e[2], len(e[0]) if e[1] is None
                               else e[0].index(e[1])))
    kw = dict(overlaps=overlaps, best_bbox=star_grasp, tree=tree, branches=ranked, **extra)
    if ranked and ranked[0][1] is not None and ranked[0][2] > config.min_overlap:
        b, k, ov = ranked[0]
        why = (f"Eq. 1: first graspable region along the branch {b}, whose part up to it "
               f"overlaps {measure} most ({ov * 1e4:.1f} cm^2)")
        return _decision(P, scene, k, scene.graspable(k), why, target, branch=b, **kw)
    # Fallback 1: a graspable region overlapping *BBox that the tree does not reach.
    in_tree = {nd.region for nd in nodes}
    rest = sorted((k for k in others if k not in in_tree and overlaps[k] > config.min_overlap),
                  key=lambda k: (-overlaps[k], k))
    i, gi = _first_graspable(scene, rest)
    if i is not None:
        return _decision(P, scene, i, gi, f"fallback: no branch has a graspable region over "
                         f"{measure}; graspable region with the largest overlap", target, **kw)
    # Fallback 2: what blocks the grasps of the target and of the tree's regions.
    block = blockers(scene, [nd.region for nd in nodes])
    i, gi = _first_graspable(scene, sorted(block, key=lambda k: (-block[k], k)))
    if i is not None:
        return _decision(P, scene, i, gi, f"fallback: nothing graspable overlaps {measure}; the "
                         f"graspable region that blocks most grasps of the target and its "
                         f"branches ({block[i]:.1f} poses)", target, **kw)
    # Fallback 3: as if the target were not seen.
    return _pick_top(P, scene, target, f"fallback: nothing graspable overlaps {measure} or blocks "
                     "its branches; largest free top region", **kw)


def blockers(scene: Scene, regions) -> dict:
    """{region: score} of the obstacles in the way of the given regions' grasps: for each region
    that has poses passing VALIDGRASP but none passing VALIDGRASPOBST, every nearby region that
    alone puts a pose past GRASPOBSTTH scores that pose, as a fraction of the region's poses."""
    bank = scene.bank
    limit = (1.0 - bank.config.grasp_obst_th) * bank.finger_area_px
    out = {}
    for k in dict.fromkeys(regions):
        cand = scene.edge_candidates(k)
        if not len(cand) or scene.graspable(k) is not None:
            continue
        for o in scene.obstacle_set(k):
            blocked = obstacle_weighted_area(bank, scene.occ[o], cand) > limit
            if blocked.any():
                out[o] = out.get(o, 0.0) + float(blocked.mean())
    return out


def baseline_plan(scene: Scene, target: Optional[int],
                  config: PlannerConfig = PlannerConfig()) -> PlanDecision:
    """Algorithm 6: the target when seen and graspable, else the largest free top region
    (REGIONWITHMAXAREA over regions with nothing on top), checked graspable: when it is not,
    the next largest free top region, then the largest graspable region of any kind. While
    the target is not seen the free top regions come in the order NBO takes them
    (PlannerConfig.unseen_target_order), so that the two differ only where Alg. 1 does."""
    P = "baseline"
    if target is None:
        return pick_for_unseen_target(P, scene, config)
    g = scene.graspable(target)
    if g is not None:
        return _decision(P, scene, target, g, "target seen and graspable", target)
    return _pick_top(P, scene, target, "target not graspable: largest region with nothing on top")


# ------------------------------------------------------------------------------------------
# LeafSystems


def target_centroid(seg: Segmentation) -> Optional[np.ndarray]:
    """Centroid in W of the segmentation's target region, or None when the target is not seen."""
    t = seg.target_index
    if t is None or not 0 <= t < len(seg.regions) or not len(seg.regions[t].points):
        return None
    return np.asarray(seg.regions[t].points, float).mean(axis=0)


class PlannerSystem(LeafSystem):
    """The ports every planner shares; subclasses implement plan(context) -> PlanDecision.

    Input "segmentation" (the camera frame's regions), "target_estimate" (read only when
    needed) and "exclusions" (the grasps and objects not to try again; optional); output
    "decision" (abstract PlanDecision), computed on demand."""

    def __init__(self, name: str, config: PlannerConfig, gripper: GripperGeometry,
                 grid: TableGrid = TableGrid()):
        super().__init__()
        self.set_name(name)
        check_planner_config(config, gripper)
        self._config = config
        self._bank = GraspFilterBank(grid, config.grasp, gripper)
        self._segmentation = self.DeclareAbstractInputPort(
            name="segmentation", model_value=AbstractValue.Make(Segmentation()))
        self._target_estimate = self.DeclareAbstractInputPort(
            name="target_estimate", model_value=AbstractValue.Make(TargetEstimate()))
        self._exclusions = self.DeclareAbstractInputPort(
            name="exclusions", model_value=AbstractValue.Make(Exclusions()))
        inputs = [self._segmentation, self._target_estimate, self._exclusions] + \
            self._declare_inputs()
        self.DeclareAbstractOutputPort(
            name="decision", alloc=lambda: AbstractValue.Make(PlanDecision()), calc=weak(self._calc),
            prerequisites_of_calc={p.ticket() for p in inputs})

    def _declare_inputs(self) -> list:
        """Further input ports of a subclass (declared before "decision")."""
        return []

    def plan(self, context) -> PlanDecision:
        raise NotImplementedError

    def _calc(self, context, output):
        seg = self._segmentation.Eval(context)  # perception first: it is timed on its own
        t0 = time.perf_counter()
        d = self.plan(context)
        d.elapsed_ms = 1e3 * (time.perf_counter() - t0)
        d.target_W = target_centroid(seg)
        output.set_value(d)

    @property
    def bank(self) -> GraspFilterBank:
        return self._bank

    @property
    def config(self) -> PlannerConfig:
        return self._config

    def _scene(self, context):
        seg = self._segmentation.Eval(context)
        exclusions = self._exclusions.Eval(context) if self._exclusions.HasValue(context) else None
        return seg, Scene.from_segmentation(seg, self._bank, exclusions)


class NextBestOption(PlannerSystem):
    """NBO (Algorithm 1). Reads "target_estimate" only when the target is seen and either not
    graspable (T_e is then the estimate joined with the visible target), partly covered or
    cut by the image's edge."""

    def __init__(self, config: PlannerConfig, gripper: GripperGeometry,
                 grid: TableGrid = TableGrid()):
        super().__init__("nbo_planner", config, gripper, grid)

    def plan(self, context) -> PlanDecision:
        seg, scene = self._scene(context)
        t = seg.target_index
        te = None
        # T_e is needed where the target is not graspable (Eq. 2), and where it is but lies
        # partly under others or partly out of view: the grasp is then centred on the whole
        # shape, not on the part in view, so the target does not pivot in the grasp while it
        # is carried, and its centre, not that of the part in view, is set down at the place.
        if t is not None and (scene.graspable(t) is None or scene.on_top[t] or scene.cut[t]):
            te = self._target_estimate.Eval(context)
        return nbo_plan(scene, t, te, self._config)


class BaselinePlanner(PlannerSystem):
    """Baseline (Algorithm 6); "target_estimate" is declared for port compatibility and unused."""

    def __init__(self, config: PlannerConfig, gripper: GripperGeometry,
                 grid: TableGrid = TableGrid()):
        super().__init__("baseline_planner", config, gripper, grid)

    def plan(self, context) -> PlanDecision:
        seg, scene = self._scene(context)
        return baseline_plan(scene, seg.target_index, self._config)
