"""nbo-task: the Next Best Option planner (paper 000, Alg. 1) with *BBox chosen among grasps
that are valid and suitable for the task (the grasp metric of thesis 001).

For an object target with a task, Eq. 2-3 become: among the candidate grasps of the target
(systems/task_grasping.py) that are valid (Eq. 3: the gripper fits with the table and the
target itself, obstacles aside), reachable by the arm and task-suitable (m_suit under the
threshold), *BBox is the one whose swept gripper meets the fewest points of other regions,
ties to the most suitable. If nothing is in its way, and the arm reaches it with its links
clear of the bags the camera sees (systems/arm_clearance.py), the target is picked with it.
Otherwise its swept footprint is *BBox and Alg. 1 carries on as in NBO (the tree, Eq. 1, the
fallbacks: systems/nbo.choose_by_tree): the bag on the handle goes before the bag on the rim
when the task needs the handle, and the other way round when it needs the rim.
Without a valid suitable candidate (or none the arm reaches) the most suitable valid one the arm
reaches stands in, blocked or not (said in the reason); when the arm reaches none, the most
suitable valid ones turned about their closing axis toward straight down (`turned_candidate`:
a handle turned away from the arm, taken from above); when the arm reaches no suitable one,
nor a turned one, and nothing lies on the target, a push of the target whose predicted motion
brings a suitable grasp in reach goes first (systems/task_push.py: another grasp would fail
the task for the whole episode; a push is not a carry); without any valid candidate, plain NBO
plans (top-down grasps of the target's footprint). Whichever grasp picks the target, it is set
down upright when its model is posed and the arm reaches the tilted place (set_down_upright).
With the target's mesh posed, the posed mesh is a rigid obstacle to every bag's grasp
(Scene.make_solid, TaskGraspConfig.solid_target): a bag's finger does not land on its rim.
"""

import math
from collections.abc import Callable

import numpy as np
from pydrake.math import RigidTransform

from pile_retrieval.models import robot
from pile_retrieval.systems.arm_clearance import SeenColumns
from pile_retrieval.systems.baseline import pick_for_unseen_target
from pile_retrieval.systems.camera import as_matrix
from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.nbo import choose_by_tree, nbo_plan
from pile_retrieval.systems.pick_interface import PickAndPlaceParams, PickRequest
from pile_retrieval.systems.pick_motion import flipped, waypoints
from pile_retrieval.systems.plan_types import NboDetails, PlanDecision, PlannerConfig, TaskDetails
from pile_retrieval.systems.planner import PlannerSystem
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.scene import Scene, regions_above
from pile_retrieval.systems.stuck import push_decision
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.systems.task_grasping import (
    TaskCandidate,
    TaskGraspConfig,
    assess_candidate,
    gripper_boxes,
    gripper_footprint,
    object_cloud,
    part_fitter,
    turned_toward_above,
)
from pile_retrieval.systems.task_push import target_push

P = "nbo-task"


def excluded(c: TaskCandidate, exclusions) -> bool:
    """A candidate near a grasp the supervisor excluded (Exclusions.near_grasp)."""
    if exclusions is None:
        return False
    p, y = c.X_WG[:3, 3], c.X_WG[:3, 1]
    theta = math.atan2(y[1], y[0]) % math.pi
    return bool(exclusions.near_grasp(p[0], p[1], theta))


def as_grasp(c: TaskCandidate, gripper) -> Grasp:
    """The Grasp (pick and place's input) of a candidate; corners: its boxes' footprint."""
    import cv2

    X = c.X_WG
    y = X[:3, 1]
    pts = np.vstack(
        [
            (
                (np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * h)
                @ R.T
                + ctr
            )[:, :2]
            for ctr, R, h in gripper_boxes(X, c.opening, gripper)
        ]
    )
    corners = cv2.boxPoints(cv2.minAreaRect(pts.astype(np.float32))).astype(float)
    return Grasp(
        X_WG=RigidTransform(X),
        width=c.opening,
        x=float(X[0, 3]),
        y=float(X[1, 3]),
        theta=float(math.atan2(y[1], y[0]) % math.pi),
        object_width=c.object_width,
        response=1.0,
        obstacle_response=1.0,
        z_top=float(c.p_W[2]),
        z_support=0.0,
        corners_W=corners,
    )


def object_reference(te: TargetEstimate) -> tuple:
    """(p_WO, place height): the centre of the posed model's bounds and its height above the
    model's lowest point."""
    P_W = np.asarray(te.points, float)
    c = 0.5 * (P_W.min(axis=0) + P_W.max(axis=0))
    return c, float(c[2] - P_W[:, 2].min())


def upright_reference(te: TargetEstimate) -> tuple | None:
    """(p_WO, place height, up_W) for setting the posed model down upright: the centre of its
    bounds (object_reference's), its height above the model's lowest point with the model's z
    vertical, and that z axis in W; None without a posed model (te.X_WO)."""
    if te.X_WO is None or not len(te.points):
        return None
    c, _ = object_reference(te)
    z_O = np.asarray(te.X_WO, float)[:3, 2]
    return c, float(np.max((c - np.asarray(te.points, float)) @ z_O)), z_O


def set_down_upright(d: PlanDecision, te: TargetEstimate | None, reaches: Callable) -> None:
    """Has the target of pick decision `d` set down upright (PlanDecision.up_W) when its model
    is posed and the arm reaches the grasp and the upright place poses (reaches: (X_WG, p_WO,
    height, up_W) -> bool); else `d` stays as it is: set down as held."""
    grasp = d.grasp if d.is_target else None
    ref = None if te is None or grasp is None else upright_reference(te)
    if grasp is None or ref is None:
        return
    p_WO, h, up_W = ref
    if reaches(grasp.X_WG.GetAsMatrix4(), p_WO, h, up_W):
        d.p_WO, d.place_height, d.up_W = p_WO, h, up_W


def mark_suitable(
    cands: list,
    threshold: float,
    at_least: int,
    reachable: Callable[[np.ndarray], bool] = lambda X: True,
) -> None:
    """Marks the candidates whose m_suit is at most the threshold, and in any case the
    `at_least` most suitable valid ones the arm reaches, as task-suitable; fills
    TaskCandidate.reachable where that needed asking (most suitable first; the planner asks
    for the others it considers, in its order)."""
    for c in cands:
        c.suitable = bool(np.isfinite(c.m_suit) and c.m_suit <= threshold)
    found = 0
    for c in rank(cands):
        if found >= at_least:
            break
        if not (c.valid and np.isfinite(c.m_suit)):
            continue
        c.reachable = bool(reachable(c.X_WG))
        if c.reachable:
            c.suitable = True
            found += 1


def rank(cands: list) -> list:
    """Most suitable first (unscorable last)."""
    return sorted(cands, key=lambda c: (not np.isfinite(c.m_suit), c.m_suit))


def nbo_task_plan(
    scene: Scene,
    target: int | None,
    te: TargetEstimate | None,
    cands: list,
    task: str,
    threshold: float,
    config: PlannerConfig,
    task_cfg: TaskGraspConfig,
    gripper,
    reachable: Callable[[np.ndarray], bool] = lambda X: True,
    turn: Callable[[list], tuple] | None = None,
    free_reachable: Callable[[np.ndarray], bool] | None = None,
    push: Callable[[list], tuple] | None = None,
) -> PlanDecision:
    """The module docstring's rules; `cands` are assessed TaskCandidates with m_suit. turn:
    valid candidates -> (a turned candidate the arm reaches or None, its turn in degrees)
    (turned_candidate), asked when the arm reaches none of them; None: no turning.
    free_reachable: X_WG -> whether the arm reaches it clear of the bags it sees, asked of a
    candidate that would pick the target at once (no obstacle in its gripper's way; None:
    reachable): a blocked candidate only makes *BBox, and what its arm would meet may go
    with the bags the tree removes. push: suitable valid candidates -> (PushDecision, the
    grasp it brings in reach) or (None, None) (task_push.target_push), asked when the arm
    reaches none of them, nor a turned one, and nothing lies on the target; None: no push."""
    details = TaskDetails(name=task, suit_threshold=threshold, candidates=rank(cands))
    method = None if te is None else te.method
    if target is None:
        return pick_for_unseen_target(
            P, scene, config, task=details, nbo=NboDetails(estimate_method=method)
        )
    supports = scene.below[target]
    valid, pool, note = _candidate_pool(cands, supports, task)
    if not pool:
        return _as_task_decision(
            nbo_plan(scene, target, te, config),
            f"no valid candidate grasp for {task!r}",
            details,
            method,
        )
    free = task_cfg.max_obstacle_points
    star, note = _reachable_star(pool, valid, note, free, reachable, task, free_reachable)
    turned = False
    if star is None and turn is not None:
        star, angle = turn(valid)
        if star is not None:
            turned = True
            star.obstacles = {k: n for k, n in star.obstacles.items() if k not in supports}
            note = (
                f" (the arm reaches no candidate for {task!r}: the most suitable it reaches "
                f"turned {angle:.0f} deg toward above)"
            )
    suitable = [c for c in valid if c.suitable]
    lone = regions_above(scene, [target]) == {target}
    reached = star is not None and (star.suitable or turned)
    if push is not None and suitable and lone and not reached:
        decision, brought = push(suitable)
        if decision is not None:
            details.grasp = brought
            return push_decision(
                P,
                decision,
                f"task push: the arm reaches no suitable grasp for {task!r} where the target "
                f"lies ({decision.reason})",
                task=details,
                nbo=NboDetails(estimate_method=method),
            )
    if star is None:
        return _as_task_decision(
            nbo_plan(scene, target, te, config),
            f"no reachable candidate grasp for {task!r}",
            details,
            method,
        )
    details.grasp = star
    if star.n_obstacle_points <= free:
        return _free_grasp_decision(scene, target, te, star, note, details, method, gripper)
    weight = gripper_footprint(star.X_WG, star.opening, gripper, task_cfg, scene.bank.grid).astype(
        float
    )
    others = [k for k in range(len(scene)) if k != target and k not in supports]
    return choose_by_tree(
        P,
        scene,
        target,
        weight,
        as_grasp(star, gripper),
        "*BBox (the task grasp's gripper)" + note,
        others,
        config,
        estimate_method=method,
        task=details,
    )


def _candidate_pool(cands: list, supports, task: str) -> tuple:
    """(valid, pool, note): the candidates' obstacles without the target's supports, the valid
    candidates, and the pool to choose from: the suitable valid ones, else all valid ones
    (`note` then says so); the pool is empty only without a valid candidate."""
    for c in cands:
        c.obstacles = {k: n for k, n in c.obstacles.items() if k not in supports}
    valid = [c for c in cands if c.valid]
    pool = [c for c in valid if c.suitable]
    note = ""
    if not pool and valid:
        pool, note = valid, f" (no valid grasp is suitable for {task!r}: the most suitable)"
    return valid, pool, note


def _reachable_star(
    pool: list,
    valid: list,
    note: str,
    free: int,
    reachable: Callable,
    task: str,
    free_reachable: Callable | None = None,
) -> tuple:
    """(star, note): the first candidate of the pool the arm reaches in the pool's order (a
    free one: by free_reachable, if given); without one among suitable grasps, the most
    suitable valid one it reaches (`note` says so). star is None when the arm reaches none."""

    def order(c):
        """Among suitable grasps the freest, then the most suitable; without a suitable one,
        the most suitable (uncovered first if blocked)."""
        blocked = c.n_obstacle_points > free
        return (
            (blocked, c.n_obstacle_points if blocked else 0, c.m_suit) if not note else (c.m_suit,)
        )

    def reaches(c):
        if free_reachable is not None and c.n_obstacle_points <= free:
            if c.reachable is not False and c.arm_clear is None:
                c.arm_clear = bool(free_reachable(c.X_WG))
                if c.arm_clear:  # the same IK solutions, passing more checks: reachable too
                    c.reachable = True
            if c.reachable is None:  # for the record: reached, but not clear of the bags
                c.reachable = bool(reachable(c.X_WG))
            return bool(c.arm_clear)
        if c.reachable is None:
            c.reachable = bool(reachable(c.X_WG))
        return c.reachable

    star = next((c for c in sorted(pool, key=order) if reaches(c)), None)
    if star is None and not note:  # no suitable grasp the arm reaches: the most suitable it does
        note = f" (no suitable grasp for {task!r} is reachable: the most suitable reachable)"
        star = next((c for c in sorted(valid, key=order) if reaches(c)), None)
    return star, note


def turned_candidate(
    valid: list,
    seg,
    object_W: np.ndarray,
    fit: Callable[[np.ndarray], np.ndarray | None] | None,
    gripper,
    cfg: TaskGraspConfig,
    reachable: Callable[[np.ndarray], bool],
    exclusions=None,
    free_reachable: Callable[[np.ndarray], bool] | None = None,
    supports=(),
) -> tuple:
    """(candidate, turn in degrees) or (None, 0.0): among the most suitable valid candidates
    (at most cfg.turn_candidates), turned toward above in steps (cfg.turn_step_deg, up to
    cfg.turn_max_deg) at which each is placed on the task's part again (fit: X_WG -> placed or
    None; None: as turned), still valid and not excluded (`turned_placements`), the first the
    arm reaches in the order: free of obstacles first (at most cfg.max_obstacle_points of other
    regions' points in its path), then fewest obstacle points, then most suitable, then the
    smallest turn. A turned grasp that no bag covers is taken at once (asked free_reachable,
    if given), where a covered one only makes *BBox; the target's `supports` (region indices)
    cover none, as in nbo_task_plan. It keeps the m_suit of the grasp it was turned from and
    is not marked suitable: the metric scored the grasp before its turn."""
    turned = turned_placements(valid, seg, object_W, fit, gripper, cfg, exclusions)
    for t, _ in turned:
        t.obstacles = {k: n for k, n in t.obstacles.items() if k not in supports}
    free = cfg.max_obstacle_points

    def order(k):
        t = turned[k][0]
        blocked = t.n_obstacle_points > free
        return (blocked, t.n_obstacle_points if blocked else 0, k)

    for k in sorted(range(len(turned)), key=order):
        t, angle = turned[k]
        fn = reachable if free_reachable is None or t.n_obstacle_points > free else free_reachable
        if fn(t.X_WG):
            t.reachable = True
            t.arm_clear = True if fn is free_reachable else None
            return t, angle
    return None, 0.0


def turned_placements(
    valid: list, seg, object_W: np.ndarray, fit, gripper, cfg: TaskGraspConfig, exclusions=None
) -> list:
    """[(turned TaskCandidate, turn in degrees)], most suitable first and, per candidate,
    smallest turn first: each of the cfg.turn_candidates most suitable valid candidates turned
    toward above by every step at which it is placed on the part again, valid and not
    excluded."""
    steps = np.arange(cfg.turn_step_deg, cfg.turn_max_deg + 1e-9, cfg.turn_step_deg)
    out = []
    for c in rank(valid)[: cfg.turn_candidates]:
        last = c.X_WG
        for angle in steps:
            X = turned_toward_above(c.X_WG, float(angle))
            if np.allclose(X, last):
                break  # already as downward as its turn allows
            last = X
            placed = fit(X) if fit is not None else X
            if placed is None:
                continue
            t = assess_candidate(
                TaskCandidate(placed, c.p_W, m_suit=c.m_suit), seg, object_W, gripper, cfg
            )
            if t.valid and not excluded(t, exclusions):
                out.append((t, float(angle)))
    return out


def _free_grasp_decision(
    scene: Scene,
    target: int,
    te: TargetEstimate | None,
    star,
    note: str,
    details: TaskDetails,
    method: str | None,
    gripper,
) -> PlanDecision:
    """The target grasped by the task grasp `star`, which no obstacle covers."""
    p_WO, h = object_reference(te) if te is not None and len(te.points) else (star.p_W, None)
    return PlanDecision(
        planner=P,
        region_index=target,
        bag_name=scene.names[target],
        grasp=as_grasp(star, gripper),
        is_target=True,
        p_WO=p_WO,
        place_height=h,
        reason=f"task grasp free (m_suit {star.m_suit:.2f})" + note,
        task=details,
        nbo=NboDetails(estimate_method=method),
    )


def _as_task_decision(
    d: PlanDecision, why: str, details: TaskDetails, method: str | None
) -> PlanDecision:
    """NBO's decision `d` as nbo-task's: its reason after `why`, with the task's details."""
    d.planner, d.reason, d.task = P, f"{why}; NBO: {d.reason}", details
    d.nbo = d.nbo or NboDetails()
    d.nbo.estimate_method = method
    return d


def place_poses(place_W, release_height: float, params: PickAndPlaceParams) -> Callable:
    """(X_WG, p_WO, place height or None, up_W or None) -> [G lifted, G above the place, G at
    the place] for that grasp (RigidTransform), as pick and place will go there
    (pick_motion.waypoints): O set down at place_W's xy, at the place height above the table
    when given, else at place_W's z, release_height above it; upright with up_W (the object's
    upright axis in W at the grasp), else as held."""
    place_W = np.asarray(place_W, float)

    def poses(X_WG: RigidTransform, p_WO, height, up_W=None) -> list:
        target = place_W.copy() if height is None else np.array([*place_W[:2], height])
        R_GW = X_WG.rotation().matrix().T
        req = PickRequest(
            X_WG=X_WG,
            place=target,
            p_GO=np.linalg.solve(X_WG.GetAsMatrix4(), np.append(p_WO, 1.0))[:3],
            release_height=release_height,
            up_G=np.zeros(3) if up_W is None else R_GW @ np.asarray(up_W, float),
        )
        wp = waypoints(req, params)
        return [wp["lift"], wp["above_place"], wp["place"]]

    return poses


def ik_reachable(
    kinematics,
    approach_height: float,
    q_seed,
    place: Callable[[RigidTransform], list] | None = None,
    clear: Callable[[np.ndarray], bool] | None = None,
) -> Callable[[np.ndarray], bool]:
    """X_WG -> whether the arm reaches the grasp and its pre-grasp (either jaw assignment)
    and, with `place` (that jaw assignment's X_WG -> the poses of G at the place, place_poses
    bound to the target), those poses too, each seeded from the one before; with `clear`
    (joint positions -> bool, arm_clear_of_table), every solution must pass it."""

    def solve(X: RigidTransform, q):
        q = kinematics.ik(X, q)
        return q if q is None or clear is None or clear(q) else None

    def check(X_WG: np.ndarray) -> bool:
        for X in (RigidTransform(X_WG), flipped(RigidTransform(X_WG))):
            pre = RigidTransform(
                X.rotation(), X.translation() - approach_height * X.rotation().matrix()[:, 2]
            )
            q = solve(pre, q_seed)
            q = None if q is None else solve(X, q)
            for W in place(X) if place is not None and q is not None else []:
                q = solve(W, q)
                if q is None:
                    break
            if q is not None:
                return True
        return False

    return check


def arm_clear_of_table(kinematics, clearance: float) -> Callable[[np.ndarray], bool]:
    """q7 -> whether the arm's links below the shoulder (robot.iiwa_link_shapes from link 2 on)
    stay `clearance` above the table top (z = 0) at q7."""
    links = robot.iiwa_link_shapes()[2:]
    return lambda q: kinematics.lowest_link_z(q, links) >= clearance


def arm_clear_of_scene(
    kinematics, columns: SeenColumns, clearance: float, allowed: int = 0
) -> Callable[[np.ndarray], bool]:
    """q7 -> whether the arm's links below the shoulder (as arm_clear_of_table's) meet at most
    `allowed` of the seen columns grown by `clearance` at q7."""
    links = robot.iiwa_link_shapes()[2:]

    def clear(q) -> bool:
        ends, radii = kinematics.link_capsules(q, links)
        return columns.met_by_capsules(ends, radii, clearance) <= allowed

    return clear


def obstacle_columns(seg, target: int | None) -> SeenColumns:
    """The seen columns of every region but the target's (its supports included: they are
    solid under the arm as any bag is)."""
    pts = [
        np.asarray(r.points, float).reshape(-1, 3)
        for k, r in enumerate(seg.regions)
        if k != target and len(r.points)
    ]
    return SeenColumns(np.vstack(pts) if pts else np.zeros((0, 3)))


class NboTaskPlanner(PlannerSystem):
    """nbo-task. Inputs besides the planners' ("segmentation", "target_estimate",
    "exclusions"): "candidate_grasps" (list of CandidateGrasp, frame C), "scores" (list of
    GraspScore, one per candidate), "X_WC"; output "decision"."""

    def __init__(
        self,
        config: PlannerConfig,
        gripper,
        task: str,
        threshold: float,
        task_config: TaskGraspConfig,
        kinematics=None,
        approach_height: float = 0.14,
        q_seed=None,
        grid: TableGrid = TableGrid(),
        part=None,
        place: Callable | None = None,
    ):
        """kinematics: a ControllerKinematics to check that the arm reaches a grasp (None:
        every grasp is reachable). part: the task's part (systems/task_grasping.TaskPart) on
        which turned candidates are placed again (None: as turned). place: place_poses of the
        episode's place, whose poses the arm must reach too with the target held by the
        grasp (None: the grasp and its pre-grasp only)."""
        self._part = part
        self._task, self._threshold, self._task_cfg = task, float(threshold), task_config
        self._gripper = gripper
        self._kin, self._approach, self._q_seed = kinematics, approach_height, q_seed
        self._place = place
        super().__init__(
            "nbo_task_planner",
            config,
            gripper,
            grid,
            extra=(("candidate_grasps", []), ("scores", []), ("X_WC", RigidTransform())),
        )

    def candidates(self, context, seg, te, reachable: Callable | None = None) -> list:
        """The candidates in W, scored and assessed; reachable: X_WG -> bool (None: the
        reach_check of te)."""
        reachable = reachable or self.reach_check(te)
        X_WC = as_matrix(self.port("X_WC").Eval(context))
        raw = self.port("candidate_grasps").Eval(context)
        scores = self.port("scores").Eval(context) if raw else []
        obj = object_cloud(seg, te, self._task_cfg.model_distance)
        excl = self.optional(context, "exclusions")
        out = []
        for cg, sc in zip(raw, scores):
            c = TaskCandidate(X_WC @ cg.X_CG, X_WC[:3, :3] @ cg.p_C + X_WC[:3, 3])
            c.m_suit = float(sc.m_suit) if sc.scorable else float("inf")
            assess_candidate(c, seg, obj, self._gripper, self._task_cfg)
            if c.valid and excluded(c, excl):
                c.valid, c.why_invalid = False, "excluded (failed or unreachable before)"
            out.append(c)
        mark_suitable(out, self._threshold, self._task_cfg.min_suitable, reachable)
        return out

    def reach_check(
        self, te: TargetEstimate | None, columns: SeenColumns | None = None, M_W=None
    ) -> Callable[[np.ndarray], bool]:
        """X_WG -> whether the arm reaches it (ik_reachable), with the place's poses for the
        target at its estimate (object_reference; moved by M_W (4x4) when given: a push's
        predicted motion), set down as held, when a place is given; with `columns` (the other
        regions', obstacle_columns), its links clear of them."""
        poses = self._place
        if self._kin is None or poses is None or te is None or not len(te.points):
            return self._reach_with(None, columns)
        p_WO, h = object_reference(te)
        if M_W is not None:
            p_WO = M_W[:3, :3] @ p_WO + M_W[:3, 3]
        return self._reach_with(lambda X: poses(X, p_WO, h), columns)

    def upright_reach(self, columns: SeenColumns | None = None) -> Callable:
        """(X_WG, p_WO, height, up_W) -> whether the arm reaches the grasp X_WG and the place's
        poses with the target set down upright (set_down_upright's `reaches`), clear of
        `columns` as reach_check's."""
        poses = self._place

        def reaches(X_WG: np.ndarray, p_WO, height: float, up_W) -> bool:
            place = None if poses is None else lambda X: poses(X, p_WO, height, up_W)
            return self._reach_with(place, columns)(X_WG)

        return reaches

    def _scene_columns(self, seg) -> SeenColumns | None:
        """The columns the arm must keep clear of (obstacle_columns), None when not checked
        (arm_scene_clearance < 0) or there are none."""
        if self._kin is None or self._task_cfg.arm_scene_clearance < 0.0:
            return None
        columns = obstacle_columns(seg, seg.target_index)
        return columns if len(columns) else None

    def _reach_with(
        self, place: Callable | None, columns: SeenColumns | None = None
    ) -> Callable[[np.ndarray], bool]:
        if self._kin is None:
            return lambda X: True
        cfg = self._task_cfg
        checks = []
        if cfg.arm_table_clearance >= 0.0:
            checks.append(arm_clear_of_table(self._kin, cfg.arm_table_clearance))
        if columns is not None:
            checks.append(
                arm_clear_of_scene(
                    self._kin, columns, cfg.arm_scene_clearance, cfg.max_obstacle_points
                )
            )
        clear = (lambda q: all(c(q) for c in checks)) if checks else None
        return ik_reachable(self._kin, self._approach, self._q_seed, place, clear)

    def plan(self, context) -> PlanDecision:
        seg, scene = self._scene(context)
        t = seg.target_index
        te = self.port("target_estimate").Eval(context) if t is not None else None
        if self._task_cfg.solid_target and te is not None and te.X_WO is not None:
            scene.make_solid(t, te.points)
        reachable = self.reach_check(te)
        columns = self._scene_columns(seg)
        clear_reach = self.reach_check(te, columns)
        cands = self.candidates(context, seg, te, reachable) if t is not None else []
        turn = None
        if t is not None and self._task_cfg.turn_candidates > 0:

            def turn(valid):  # asked only when the arm reaches no candidate
                cfg, g = self._task_cfg, self._gripper
                obj = object_cloud(seg, te, cfg.model_distance)
                fit = part_fitter(self._part, te, g, cfg)
                excl = self.optional(context, "exclusions")
                return turned_candidate(
                    valid, seg, obj, fit, g, cfg, reachable, excl, clear_reach, scene.below[t]
                )

        push = None
        if t is not None and self._task_cfg.target_pushes > 0 and self._config.push.enabled:

            def push(suitable):  # asked only when the arm reaches none of them
                cfg = self._task_cfg
                obj = object_cloud(seg, te, cfg.model_distance)
                return target_push(
                    scene,
                    t,
                    suitable,
                    seg,
                    obj,
                    self._gripper,
                    cfg,
                    self._config.push,
                    lambda X, M: self.reach_check(te, columns, M)(X),
                )

        d = nbo_task_plan(
            scene,
            t,
            te,
            cands,
            self._task,
            self._threshold,
            self._config,
            self._task_cfg,
            self._gripper,
            reachable,
            turn,
            clear_reach,
            push,
        )
        set_down_upright(d, te, self.upright_reach(columns))
        return d
