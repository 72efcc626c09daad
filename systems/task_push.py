"""A push of the target that brings a task grasp within the arm's reach (nbo-task).

A mug lying at the far edge of the pile, or lying with its rim turned away from the robot, or
standing with its handle on the far side, may show the part its task needs with grasps that
are valid and suitable yet out of the arm's reach: their approach points back at the robot.
Picking it by another grasp fails the task for the whole episode (the task grasp is judged
over every carry). A push is not a carry: the closed gripper slides or turns the target on the
table, and the next image is planned afresh.

Two kinds of push of the target region, each with the planar motion predicted for it:
- shifts: the push planner's candidates (push_planning.push_candidates: from behind the
  region, through its centroid), the fingertips lowered to TaskGraspConfig.target_push_height
  so that a tall object slides rather than tips; predicted as the footprint's rigid shift
  (predict_push);
- turns (turn_moves): at either end of the footprint's long axis, across that axis, at the
  region's mid-height (where a handle is); predicted as a turn about the footprint's centroid
  by the push distance over the lever (the contact's distance from the centroid), in the sense
  the push's moment gives; not taken where the turning footprint runs into another region
  (turn_blocked). The real motion also shifts the target; the next image measures it.
A shift that another region blocks, or that would move another region along, is not taken.

The target's most suitable valid grasps (TaskGraspConfig.target_push_grasps) are moved with
the predicted motion and assessed again there (valid, the gripper clear of the other regions);
a push is kept when the arm reaches one of them (`reaches`: the grasp and the place's poses,
as the planner checks every grasp). The shortest such push wins, shifts before turns and the
smaller turn first at one distance; ties to the seeded draw of PushConfig.seed.

At most TaskGraspConfig.target_pushes target pushes are made since the last successful pick
(Exclusions.pushed); the push planner's exclusions keep one that gave nothing from being made
again.

Frames: W world (z up, table top z = 0). A motion M_W (4x4) maps the target's points where
they are to where the push is predicted to take them.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from pile_retrieval.systems.push_planning import (
    PushCandidate,
    PushPrediction,
    centroid_xy,
    chosen_push,
    graspable_regions,
    gripper_fits,
    moving_set,
    predict_push,
    push_allowed,
    push_candidates,
    rear_contact,
    regions_of_interest,
    seen_tops,
    start_point,
)
from pile_retrieval.systems.push_types import PushConfig
from pile_retrieval.systems.region_refinement import principal_axes
from pile_retrieval.systems.scene import Scene
from pile_retrieval.systems.task_grasping import TaskCandidate, TaskGraspConfig, assess_candidate

# A turn push needs a lever (the contact's distance from the centroid) of at least this, m.
MIN_LEVER = 0.03


@dataclass
class TargetMove:
    """A push of the target and the planar motion predicted for it."""

    push: PushCandidate
    # The target's predicted motion in W (4x4), and its turn about z, degrees.
    M_W: np.ndarray
    turn_deg: float


def planar_motion(c_xy, turn: float, shift_xy=(0.0, 0.0)) -> np.ndarray:
    """(4, 4): a turn by `turn` (rad) about the vertical through c_xy, then a shift in xy."""
    c, s = math.cos(turn), math.sin(turn)
    M = np.eye(4)
    M[:2, :2] = [[c, -s], [s, c]]
    c_xy = np.asarray(c_xy, float)
    M[:2, 3] = c_xy - M[:2, :2] @ c_xy + np.asarray(shift_xy, float)
    return M


def moved(c: TaskCandidate, M_W: np.ndarray) -> TaskCandidate:
    """The candidate moved by M_W, with its m_suit only (to be assessed again)."""
    return TaskCandidate(M_W @ c.X_WG, M_W[:3, :3] @ c.p_W + M_W[:3, 3], m_suit=c.m_suit)


def shift_moves(scene: Scene, i: int, cfg: PushConfig, height: float, tops) -> list:
    """[(TargetMove, PushPrediction)]: region i's push candidates (push_candidates) with their
    start lowered to `height` (at most their own), where the closed gripper still fits and the
    push is not blocked; each predicted as the footprint's shift."""
    out = []
    c_xy = centroid_xy(scene, i)
    for cand in push_candidates(scene, cfg, regions=[i]):
        p = np.array(cand.p_W_start, float, copy=True)
        p[2] = min(p[2], height)
        if not gripper_fits(scene, tops, p, cand.direction, cfg):
            continue
        cand = replace(cand, p_W_start=p)
        pred = predict_push(scene, cand, cfg)
        if not pred.blocked:
            out.append((TargetMove(cand, planar_motion(c_xy, 0.0, pred.displacement), 0.0), pred))
    return out


def turn_moves(scene: Scene, i: int, cfg: PushConfig, tops) -> list:
    """[(TargetMove, PushPrediction)]: region i pushed across its long axis at either end (the
    contact half a pad's width inside the end), both ways, at its mid-height, by each of the
    configured distances; predicted as a turn about the centroid by distance / lever in the
    sense of the push's moment; where the closed gripper fits, the push is allowed and not
    blocked."""
    ii, jj = np.nonzero(scene.occ[i])
    if len(ii) < 3:
        return []
    xy = scene.bank.grid.to_world_xy(ii, jj)
    c_xy = xy.mean(axis=0)
    a = principal_axes(xy)[0]
    along = (xy - c_xy) @ a
    half_pad = 0.5 * scene.bank.gripper.pad_width
    still = _turn_prediction(scene, i)
    out = []
    for end in (float(along.max()) - half_pad, float(along.min()) + half_pad):
        if abs(end) < MIN_LEVER:
            continue
        for d in (np.array([-a[1], a[0]]), np.array([a[1], -a[0]])):
            n_d = np.array([-d[1], d[0]])
            e = c_xy + end * a
            contact = rear_contact(scene, i, d, offset=float((e - c_xy) @ n_d))
            p = start_point(scene, i, d, cfg, contact=contact)
            if not gripper_fits(scene, tops, p, d, cfg):
                continue
            r = contact - c_xy
            sense = math.copysign(1.0, r[0] * d[1] - r[1] * d[0])
            for dist in cfg.distances:
                cand = PushCandidate(i, p, d, float(dist), cfg.standoff)
                if not push_allowed(scene, cand, cfg):
                    continue
                turn = sense * dist / abs(end)
                if turn_blocked(scene, i, c_xy, turn, cfg):
                    continue
                move = TargetMove(cand, planar_motion(c_xy, turn), math.degrees(turn))
                out.append((move, still))
    return out


def turn_blocked(scene: Scene, i: int, c_xy, turn: float, cfg: PushConfig) -> bool:
    """Whether region i's footprint, turned about c_xy by a third, two thirds and all of
    `turn` (rad), runs into another region (one not moving with it nor under it) by more than
    cfg.contact_overlap, or off the grid."""
    g = scene.bank.grid
    ii, jj = np.nonzero(scene.occ[i])
    xy = g.to_world_xy(ii, jj)
    keep = moving_set(scene, i) | set(scene.below[i])
    others = np.zeros_like(scene.occ[i])
    for k in range(len(scene)):
        if k not in keep:
            others |= scene.occ[k]
    limit = cfg.contact_overlap / g.resolution**2
    for f in (1 / 3, 2 / 3, 1.0):
        M = planar_motion(c_xy, f * turn)
        p = xy @ M[:2, :2].T + M[:2, 3]
        pi, pj = g.to_pixel(np.column_stack([p, np.zeros(len(p))]))
        if not g.inside(pi, pj).all():
            return True
        if int(others[pi, pj].sum()) > limit:
            return True
    return False


def _turn_prediction(scene: Scene, i: int) -> PushPrediction:
    """A turn push's record: region i (and what lies on it) moves, no shift is predicted."""
    moving = moving_set(scene, i)
    return PushPrediction(
        displacement=np.zeros(2),
        blocked=False,
        shortened=False,
        moved=sorted(moving),
        graspable=graspable_regions(scene, regions_of_interest(scene, moving)),
        free_space=0.0,
    )


def target_push(
    scene: Scene,
    target: int,
    suitable: list,
    seg,
    object_W: np.ndarray,
    gripper,
    task_cfg: TaskGraspConfig,
    push_cfg: PushConfig,
    reaches: Callable[[np.ndarray, np.ndarray], bool],
) -> tuple:
    """(PushDecision, the grasp it brings in reach, at the target's predicted place, marked
    suitable and reachable) or (None, None): the module docstring's push of region `target`.
    suitable: the target's suitable valid TaskCandidates; object_W: the target's points in W;
    reaches: (X_WG, M_W) -> whether the arm reaches the grasp X_WG and the place's poses with
    the target moved by M_W (4x4)."""
    if not suitable or len(scene.exclusions.pushed) >= task_cfg.target_pushes:
        return None, None
    tops = seen_tops(scene)
    moves = shift_moves(scene, target, push_cfg, task_cfg.target_push_height, tops)
    moves += turn_moves(scene, target, push_cfg, tops)
    keep = frozenset(moving_set(scene, target))
    moves = [(m, p) for m, p in moves if frozenset(p.moved) == keep]
    draw = np.random.default_rng(push_cfg.seed).permutation(len(moves))
    grasps = sorted(suitable, key=lambda c: c.m_suit)[: task_cfg.target_push_grasps]
    supports = set(scene.below[target])

    def order(k):
        m = moves[k][0]
        return (m.push.distance, abs(m.turn_deg), draw[k])

    for k in sorted(range(len(moves)), key=order):
        move, pred = moves[k]
        M = move.M_W
        obj = object_W @ M[:3, :3].T + M[:3, 3]
        for g in grasps:
            c = assess_candidate(moved(g, M), seg, obj, gripper, task_cfg)
            blocking = sum(n for r, n in c.obstacles.items() if r not in supports)
            if not c.valid or blocking > task_cfg.max_obstacle_points or not reaches(c.X_WG, M):
                continue
            c.suitable, c.reachable = True, True
            kind = f"turn {move.turn_deg:+.0f} deg" if move.turn_deg else "shift"
            reason = (
                f"task_reach: the shortest of {len(moves)} target pushes ({kind}) that brings "
                f"a suitable grasp (m_suit {g.m_suit:.2f}) within the arm's reach"
            )
            return chosen_push(scene, move.push, pred, "task_reach", reason, len(moves)), c
    return None, None
