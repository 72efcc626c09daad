"""The baseline planner (paper 000, Algorithm 6) and its rule, which NBO shares: the largest
free top region (REGIONWITHMAXAREA over the regions with nothing on top), checked graspable,
and its fallbacks (pick_top); while the target is not seen both planners take the free top
regions in the order PlannerConfig.unseen_target_order names (pick_for_unseen_target).
"""

from pile_retrieval.systems.plan_types import PlanDecision, PlannerConfig
from pile_retrieval.systems.scene import (
    UNSEEN_TARGET_ORDERS,
    Scene,
    by_area,
    first_graspable,
    region_decision,
    top_regions,
)
from pile_retrieval.systems.stuck import when_stuck


def pick_for_unseen_target(planner: str, scene: Scene, config: PlannerConfig, **kw) -> PlanDecision:
    """The target is not seen: the first graspable free top region in the order
    PlannerConfig.unseen_target_order names (then pick_top's fallbacks)."""
    what = "largest" if config.unseen_target_order == "area" else "highest"
    return pick_top(
        planner,
        scene,
        None,
        f"target not seen: {what} region with nothing on top",
        config,
        UNSEEN_TARGET_ORDERS[config.unseen_target_order],
        **kw,
    )


def pick_top(
    planner: str,
    scene: Scene,
    target: int | None,
    reason: str,
    config: PlannerConfig,
    order=by_area,
    **kw,
) -> PlanDecision:
    """REGIONWITHMAXAREA over the free top regions (or another `order` of them: by_height),
    checked graspable; fallback: the next top region in that order, then any other graspable
    region by area; without any, systems/stuck.py's when_stuck."""
    tops = order(scene, top_regions(scene, exclude={target}))
    i, g = first_graspable(scene, tops)
    if i is not None:
        skipped = [scene.names[k] or k for k in tops[: tops.index(i)]]
        note = f" (larger top regions {skipped} not graspable)" if skipped else ""
        return region_decision(planner, scene, i, g, reason + note, target, **kw)
    rest = by_area(scene, [k for k in range(len(scene)) if k not in tops and k != target])
    i, g = first_graspable(scene, rest)
    if i is not None:
        return region_decision(
            planner,
            scene,
            i,
            g,
            reason + "; fallback: no top region graspable, largest graspable region",
            target,
            **kw,
        )
    # No region has a valid grasp (tight neighbours everywhere): a yielding grasp, a push or
    # the least obstructed grasp of the target when nothing lies on it, else of the free top
    # regions, else of any region (systems/stuck.py). A failed pick or push is excluded and the
    # planner chooses again.
    free_target = [target] if target is not None and not scene.on_top[target] else []
    others = [target] if target is not None and not free_target else []
    return when_stuck(
        planner, scene, target, reason, free_target + tops + rest + others, config, **kw
    )


def baseline_plan(
    scene: Scene, target: int | None, config: PlannerConfig = PlannerConfig()
) -> PlanDecision:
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
        return region_decision(P, scene, target, g, "target seen and graspable", target)
    return pick_top(
        P, scene, target, "target not graspable: largest region with nothing on top", config
    )
