"""The Next Best Option planner (paper 000, Algorithm 1, Eq. 1-3) on a Scene: T_e, *BBox (by
weighted area or by removals), the tree rooted at the target over the on-top graph (hand-written:
no library does it), Eq. 1 over its branches and the fallbacks (blockers, then the baseline's
rule).

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

from collections import deque
from dataclasses import dataclass

import numpy as np

from pile_retrieval.systems.baseline import pick_for_unseen_target, pick_top
from pile_retrieval.systems.grasping import (
    Grasp,
    GraspCandidates,
    best_bbox,
    edge_responses,
    make_grasp,
    obstacle_weighted_area,
    reduce_to_image,
)
from pile_retrieval.systems.plan_types import NboDetails, PlanDecision, PlannerConfig
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene, first_graspable, region_decision, regions_above


@dataclass
class TreeNode:
    region: int
    parent: int | None  # index into the node list, None for the root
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


def target_image(scene: Scene, target: int, te: TargetEstimate | None) -> np.ndarray:
    """T_e on the grid: the estimate's footprint (or its points' occupancy) joined with the
    observed target region (without an estimate T_e is the region itself)."""
    img = scene.occ[target].copy()
    if te is not None:
        if te.footprint is not None and te.footprint.shape == img.shape:
            img |= te.footprint.astype(bool)
        elif te.points is not None and len(te.points):
            img |= reduce_to_image(te.points, scene.bank.grid)
    return img


def best_bbox_by_removals(
    scene: Scene, target: int, te_img: np.ndarray, others: list, config: PlannerConfig
) -> GraspCandidates | None:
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
        per = np.stack(
            [
                bank.correlate_at(scene.occ[k], bank.obst_filters, cand.pose, cand.i, cand.j)
                for k in near
            ],
            axis=1,
        )
    else:
        per = np.zeros((len(cand), 0))
    area = np.clip(per, 0, None).sum(axis=1)
    th = config.bbox_region_overlap
    if th < 0:
        th = (1.0 - bank.config.grasp_obst_th) * bank.finger_area_px
    hit = per > th
    # One cost per distinct set of overlapped regions (few), spread back to the poses.
    patterns, inverse = np.unique(hit, axis=0, return_inverse=True)
    pattern_cost = np.array(
        [
            len(regions_above(scene, [near[c] for c in np.flatnonzero(h)]) - {target})
            for h in patterns
        ],
        dtype=float,
    )
    cost = pattern_cost[inverse.ravel()]
    k = np.lexsort((-cand.edge, np.round(area, 6), cost))[0]
    best = cand.take(np.array([k]))
    best.obst = np.clip(1.0 - area[[k]] / bank.finger_area_px, 0.0, 1.0)
    return best


def needs_estimate(scene: Scene, target: int | None) -> bool:
    """Whether NBO reads T_e: the target is seen and either not graspable (Eq. 2), or lies
    partly under others or partly out of view. A grasp of the target is then centred on its
    whole shape, not on the part in view (centre_on_estimate), so the target does not pivot
    in the grasp while it is carried, and its centre, not that of the part in view, is set
    down at the place."""
    return target is not None and (
        scene.graspable(target) is None or bool(scene.on_top[target]) or scene.cut[target]
    )


def centre_on_estimate(scene: Scene, target: int, te: TargetEstimate | None) -> np.ndarray:
    """T_e on the grid (target_image; the region itself without an estimate), and, with an
    estimate, the scene's grasps of the target centred on it (Scene.centre_on), a target cut
    by the image's edge completed out of view first (Scene.complete_out_of_view: that adds
    only part of the footprint to the region, so T_e stays the same). Changes `scene`."""
    te_img = target_image(scene, target, te)
    if te is not None:
        if scene.cut[target]:
            scene.complete_out_of_view(target, te_img)
        scene.centre_on(target, te_img)
    return te_img


def nbo_plan(
    scene: Scene,
    target: int | None,
    te: TargetEstimate | None = None,
    config: PlannerConfig = PlannerConfig(),
) -> PlanDecision:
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
    Without any graspable region, systems/stuck.py: a yielding grasp, a push, the least
    obstructed grasp (the free target's, then the largest free top region's, then any
    region's); without even that, the PlanDecision has neither a grasp nor a push
    ("give_up")."""
    P = "nbo"
    if target is None:
        return pick_for_unseen_target(P, scene, config)
    te_img = centre_on_estimate(scene, target, te)
    method = None if te is None else te.method
    g = scene.graspable(target)
    if g is not None:
        return region_decision(
            P,
            scene,
            target,
            g,
            "target seen and graspable",
            target,
            nbo=NboDetails(estimate_method=method),
        )
    others = [k for k in range(len(scene)) if k != target and k not in scene.below[target]]
    weight, star_grasp, measure = star_bbox(scene, target, te_img, others, config)
    return choose_by_tree(
        P, scene, target, weight, star_grasp, measure, others, config, estimate_method=method
    )


def star_bbox(
    scene: Scene, target: int, te_img: np.ndarray, others: list, config: PlannerConfig
) -> tuple:
    """*BBox on T_e (Eq. 2-3; PlannerConfig.bbox_cost) as (its obstacle filter's weight image
    on the grid, the Grasp, "*BBox"); without any pose valid on T_e, (T_e itself, None, a
    name saying so)."""
    bank = scene.bank
    if config.bbox_cost == "removals":
        star = best_bbox_by_removals(scene, target, te_img, others, config)
    else:
        star, _ = best_bbox(bank, te_img, scene.union(others))
    if star is None:  # no pose is valid even on T_e: measure what covers T_e instead
        return te_img.astype(float), None, "T_e (no valid grasp on T_e)"
    p, si, sj = int(star.pose[0]), int(star.i[0]), int(star.j[0])
    weight = bank.place(bank.obst_filters[p], si, sj)
    star_grasp = make_grasp(bank, star, 0, scene.height[target], scene.support_height(target))
    return weight, star_grasp, "*BBox"


def rank_branches(scene: Scene, nodes: list, weight: np.ndarray) -> list:
    """Eq. 1. For each branch b_j (root-to-leaf path), r_i is its first graspable region from
    the root; the branch is scored by the overlap with *BBox of its part from the root to
    r_i: what removing r_i starts to uncover (the regions between the root and r_i become
    removable in turn; those beyond r_i rest on it and are not cleared by removing it).
    Returns [(b_j, r_i or None, m^2), ...], best first."""
    res2 = scene.bank.grid.resolution**2
    ranked = []
    for b in branches(nodes):
        r_i = next((k for k in b[1:] if scene.graspable(k) is not None), None)
        part = b[1 : b.index(r_i) + 1] if r_i is not None else b[1:]
        ov = float((weight * scene.union(part)).sum() * res2) if part else 0.0
        ranked.append((b, r_i, ov))
    ranked.sort(
        key=lambda e: (e[1] is None, -e[2], len(e[0]) if e[1] is None else e[0].index(e[1]))
    )
    return ranked


def choose_by_tree(
    P: str,
    scene: Scene,
    target: int,
    weight: np.ndarray,
    star_grasp: Grasp | None,
    measure: str,
    others: list,
    config: PlannerConfig,
    estimate_method: str | None = None,
    **extra,
) -> PlanDecision:
    """Rule 3 of nbo_plan from *BBox on: `weight` is *BBox's weight image on the grid (what
    Eq. 1 overlaps are measured with), `measure` names it in the reasons, `others` are the
    regions that may overlap it; the tree, Eq. 1 and the fallbacks. The decision's NboDetails
    hold what they found and `estimate_method`; `extra` are further PlanDecision fields."""
    res2 = scene.bank.grid.resolution**2
    overlaps = {k: float((weight * scene.occ[k]).sum() * res2) for k in others}
    nodes = build_tree(scene.on_top, target, config.max_tree_nodes)
    tree = [(nd.region, None if nd.parent is None else nodes[nd.parent].region) for nd in nodes]
    ranked = rank_branches(scene, nodes, weight)

    def details(branch=None) -> NboDetails:
        return NboDetails(
            branch=[] if branch is None else branch,
            branches=ranked,
            overlaps=overlaps,
            best_bbox=star_grasp,
            tree=tree,
            estimate_method=estimate_method,
        )

    if ranked and ranked[0][1] is not None and ranked[0][2] > config.min_overlap:
        b, k, ov = ranked[0]
        why = (
            f"Eq. 1: first graspable region along the branch {b}, whose part up to it "
            f"overlaps {measure} most ({ov * 1e4:.1f} cm^2)"
        )
        return region_decision(
            P, scene, k, scene.graspable(k), why, target, nbo=details(b), **extra
        )
    kw = dict(nbo=details(), **extra)
    return fallback_decision(P, scene, target, measure, others, overlaps, nodes, config, kw)


def fallback_decision(
    P: str,
    scene: Scene,
    target: int,
    measure: str,
    others: list,
    overlaps: dict,
    nodes: list,
    config: PlannerConfig,
    kw: dict,
) -> PlanDecision:
    """The fallbacks of choose_by_tree when no branch has a graspable region over `measure`:
    `overlaps` are the Eq. 1 overlaps of `others`, `nodes` the tree, `kw` further
    PlanDecision fields."""
    # Fallback 1: a graspable region overlapping *BBox that the tree does not reach.
    in_tree = {nd.region for nd in nodes}
    rest = sorted(
        (k for k in others if k not in in_tree and overlaps[k] > config.min_overlap),
        key=lambda k: (-overlaps[k], k),
    )
    i, gi = first_graspable(scene, rest)
    if i is not None:
        return region_decision(
            P,
            scene,
            i,
            gi,
            f"fallback: no branch has a graspable region "
            f"over {measure}; graspable region with the largest overlap",
            target,
            **kw,
        )
    # Fallback 2: what blocks the grasps of the target and of the tree's regions.
    block = blockers(scene, [nd.region for nd in nodes])
    i, gi = first_graspable(scene, sorted(block, key=lambda k: (-block[k], k)))
    if i is not None:
        return region_decision(
            P,
            scene,
            i,
            gi,
            f"fallback: nothing graspable overlaps "
            f"{measure}; the graspable region that blocks most grasps of "
            f"the target and its branches ({block[i]:.1f} poses)",
            target,
            **kw,
        )
    # Fallback 3: as if the target were not seen.
    return pick_top(
        P,
        scene,
        target,
        f"fallback: nothing graspable overlaps {measure} or "
        "blocks its branches; largest free top region",
        config,
        **kw,
    )


def blockers(scene: Scene, regions) -> dict:
    """{region: score} of the obstacles in the way of the given regions' grasps: for each region
    that has poses passing VALIDGRASP but none passing VALIDGRASPOBST, every nearby region that
    alone puts a pose past GRASPOBSTTH scores that pose, as a fraction of the region's poses."""
    bank = scene.bank
    limit = (1.0 - bank.config.grasp_obst_th) * bank.finger_area_px
    out: dict[int, float] = {}
    for k in dict.fromkeys(regions):
        cand = scene.edge_candidates(k)
        if not len(cand) or scene.graspable(k) is not None:
            continue
        for o in scene.obstacle_set(k):
            blocked = obstacle_weighted_area(bank, scene.occ[o], cand) > limit
            if blocked.any():
                out[o] = out.get(o, 0.0) + float(blocked.mean())
    return out
