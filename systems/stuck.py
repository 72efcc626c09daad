"""What the planners do when no region passes VALIDGRASPOBST (packed piles: every bag's sides
touch another bag), so that a planner gives up only when no bag can be moved:

    1. a yielding grasp (Scene.yielding: the fingers press into a soft neighbour beside the
       bag instead of needing the table free), of the candidates in the caller's order;
    2. a push (systems/push_planning.py) predicted to make a region of interest graspable: the
       target, or the regions on its branch (the target first), or without a target seen the
       pushed region and its neighbours;
    3. the least obstructed grasp (Scene.least_obstructed: bean bags give way, so the fingers
       may still get in between tight neighbours);
    4. any push, not predicted blocked, of a region with neighbours, bags or a wall (the best
       of those when the best of all moves a lone region), which it moves away from them (the
       pile changes, the next image is new; a lone region gains nothing);
    5. the bags cut by the image border, left alone until now (their shape beyond it is not
       seen): a valid grasp of the part in view, else steps 1-4 on them (take_cut);
    6. nothing: the decision has neither a grasp nor a push, and the planner gives up (with
       GIVE_UP, or saying what holds the target: it lies beyond the arm's reach, or against
       a wall, see give_up_reason).

NBO and the baseline share it (pick_top's last fallback), so their comparison stays fair.

Frames: W world (z up, table top z = 0); G gripper (models/robot.py).
"""

import cv2
import numpy as np

from pile_retrieval.systems.plan_types import PlanDecision, PlannerConfig
from pile_retrieval.systems.push_planning import centroid_xy, neighbours, plan_push
from pile_retrieval.systems.push_types import PushDecision
from pile_retrieval.systems.scene import Scene, first_with, region_decision

# The decision's reason when nothing can be moved (the episode ends on it).
GIVE_UP = "no region has a valid grasp, and no yielding grasp or push moves a bag"


def push_decision(planner: str, push: PushDecision, reason: str, **kw) -> PlanDecision:
    """The decision to make `push` (`kw`: further PlanDecision fields)."""
    return PlanDecision(
        planner=planner,
        region_index=push.region_index,
        bag_name=push.bag_name,
        reason=reason,
        push=push,
        **kw,
    )


def first_yielding(scene: Scene, candidates) -> tuple:
    """(the first of `candidates` with a yielding grasp, that grasp), or (None, None)."""
    if scene.bank.config.yield_depth <= 0:
        return None, None
    return first_with(candidates, scene.yielding)


def when_stuck(
    planner: str,
    scene: Scene,
    target: int | None,
    reason: str,
    candidates: list,
    config: PlannerConfig,
    **kw,
) -> PlanDecision:
    """The decision when no region passes VALIDGRASPOBST (the module docstring's order);
    `candidates` are the regions a grasp may be tried on, in the caller's order; `kw` further
    PlanDecision fields."""
    why = f"{reason}; no region passes VALIDGRASPOBST"
    i, g = first_yielding(scene, candidates)
    if i is not None:
        press = f"{100 * g.yielding:.1f} cm" if g.yielding > 0 else "none needed"
        return region_decision(
            planner,
            scene,
            i,
            g,
            f"{why}: yielding grasp of region {i} (press {press})",
            target,
            **kw,
        )
    push = plan_push(scene, config.push) if config.push.enabled else None
    if push is not None and push.ok and push.graspable:
        return push_decision(planner, push, f"{why}: push ({push.reason})", **kw)
    i, g = first_with(candidates, scene.least_obstructed)
    if i is not None:
        return region_decision(
            planner,
            scene,
            i,
            g,
            f"{why}: the least obstructed grasp of region {i} (obstacle response "
            f"{g.obstacle_response:.2f})",
            target,
            **kw,
        )
    moved = None if push is None or not push.ok else push.region_index
    if moved is not None and not hemmed_in(scene, moved):
        crowded = {k for k in range(len(scene)) if hemmed_in(scene, k)}
        push = plan_push(scene, config.push, regions=crowded) if crowded else push
        moved = None if push is None or not push.ok else push.region_index
    if push is not None and moved is not None and hemmed_in(scene, moved):
        return push_decision(
            planner, push, f"{why}: push, no graspable region predicted ({push.reason})", **kw
        )
    cut = [k for k in range(len(scene)) if scene.cut[k] and k != target and scene.occ[k].any()]
    if cut and not scene.take_cut:
        d = take_cut(planner, scene, target, reason, cut, config, **kw)
        if d is not None:
            return d
    if push is not None and push.ok:  # the push moves a lone region: no push is made
        push = PushDecision(
            policy=push.policy,
            reason=f"{push.reason}; none frees a region, and the best moves one with no neighbours",
            considered=push.considered,
        )
    why_not = f" (push planner: {push.reason})" if push is not None else ""
    return PlanDecision(
        planner=planner,
        reason=f"{reason}; {give_up_reason(scene, target)}{why_not}",
        push=push,  # not ok: it says why there is no push
        **kw,
    )


def take_cut(
    planner: str, scene: Scene, target: int | None, reason: str, cut: list, config, **kw
) -> PlanDecision | None:
    """The decision on the bags cut by the image border (`cut`), when nothing else can be
    moved: a valid grasp of the part in view, else when_stuck's steps on them; None when
    that moves nothing either. `reason`: the caller's, as when_stuck takes it."""
    why = f"{reason}; no region passes VALIDGRASPOBST"
    alt = scene.taking_cut()
    i, g = first_with(cut, alt.graspable)
    if i is not None:
        return region_decision(
            planner,
            alt,
            i,
            g,
            f"{why}: region {i}, cut by the image's edge, has a valid grasp in view",
            target,
            **kw,
        )
    d = when_stuck(
        planner, alt, target, f"{reason}; bags cut by the image's edge", cut, config, **kw
    )
    return d if d.acts else None


def give_up_reason(scene: Scene, target: int | None) -> str:
    """Why nothing can be done: the target seen beyond the arm's reach (wholly, or its centre:
    no grasp can hold it, and a push from behind it is out of reach too), or lying against
    what no region explains (a wall: no finger fits between the two, and no push takes the
    target off it), else GIVE_UP."""
    if target is None or not scene.occ[target].any():
        return GIVE_UP
    ii, jj = np.nonzero(scene.occ[target])
    r = float(np.hypot(*centroid_xy(scene, target)))
    lo, hi = scene.bank.config.reach
    if not scene.bank.reach_mask[ii, jj].any() or not lo <= r <= hi:
        return f"the target lies {r:.2f} m from the arm's base, out of its reach ({lo}-{hi} m)"
    if touches_unknown(scene, target):
        return (
            "the target lies against an obstacle that is no bag (a wall): no finger fits "
            "between the two, and no push takes the target off it"
        )
    return GIVE_UP


def hemmed_in(scene: Scene, i: int) -> bool:
    """Whether region i has a neighbour to be pushed away from: a region, or the unexplained
    obstacle (a wall) it lies against."""
    return bool(neighbours(scene, i)) or touches_unknown(scene, i)


def touches_unknown(scene: Scene, i: int) -> bool:
    """Whether region i lies within a finger's thickness of the unexplained obstacle
    (Scene.unknown: a wall)."""
    wall = scene.wall
    if not wall.any():
        return False
    r = max(1, int(np.ceil(scene.bank.gripper.finger_thickness / scene.bank.grid.resolution)))
    near = cv2.dilate(scene.occ[i].astype(np.uint8), np.ones((2 * r + 1, 2 * r + 1), np.uint8))
    return bool((near.astype(bool) & wall).any())
