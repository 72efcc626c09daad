"""The oracle planner: the fewest removals after which the target can be grasped, found on the
simulator's truth (the reference the perception planners' actions are measured against: a
lower bound on the truth's model of the pile, not always in the simulator, where a pile
shifts after each action and bags give way to fingers).

The pile is what truth.bag_state and truth.relations say it is: every bag still in the pile
(relations.in_pile; the target always), each bag's true footprint (BagState.top_points: the
faces of its cells that look up, as the camera would see them, reduced to the planners'
TableGrid) and the on-top relation. On that Scene the oracle asks the same VALIDGRASPOBST as
NBO (systems/scene.py), so "graspable" means the same for both. Where no sequence of valid
grasps frees the target, a second search allows the planners' last resort (removal_grasp).

    inputs   "bags"          abstract dict name -> BagState   (truth.monitor.PileMonitor)
             "on_top"        abstract set of (upper, lower)   (truth.monitor.PileMonitor)
             "segmentation"  abstract Segmentation, only to name the region of the chosen bag
             "exclusions"    abstract systems.plan_types.Exclusions (optional)
    output   "decision"      abstract systems.plan_types.PlanDecision
(systems.planner.PlannerPorts declares the last two inputs and the output.)
"""

from collections import deque

import numpy as np

from pile_retrieval.models.robot import GripperGeometry
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspFilterBank
from pile_retrieval.systems.grasping import reduce_to_height, reduce_to_image
from pile_retrieval.systems.plan_types import Exclusions, PlanDecision, PlannerConfig, TruthDetails
from pile_retrieval.systems.planner import PlannerPorts, planner_bank
from pile_retrieval.systems.scene import Scene, bag_ends, reference_point
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.truth import relations


def pile_scene(
    bags: dict,
    relation: set,
    target: str,
    bank: GraspFilterBank,
    exclusions: Exclusions | None = None,
    walls=(),
) -> Scene:
    """The Scene of the bags still in the pile (and the target), in a fixed order (the
    target's index is names.index(target)), with the supervisor's exclusions and the
    scenario's walls (WallSpec) as its firm obstacle (Scene.unknown)."""
    names = [n for n in sorted(bags) if n == target or relations.in_pile(bags[n])]
    if target not in names:
        raise ValueError(f"the target {target!r} is not among the bags: {', '.join(sorted(bags))}")
    g = bank.grid
    pts = [bags[n].top_points() for n in names]
    occ = [reduce_to_image(p, g) for p in pts]
    height = [reduce_to_height(p, g) for p in pts]
    idx = {n: i for i, n in enumerate(names)}
    graph: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for upper, lower in relation:
        if upper in idx and lower in idx:
            graph[idx[lower]].append(idx[upper])
    return Scene(
        bank,
        occ,
        height,
        [o.sum() for o in occ],
        graph,
        names,
        exclusions,
        names.index(target),
        unknown=wall_heights(walls, g),
    )


def wall_heights(walls, grid: TableGrid) -> np.ndarray:
    """Height image of the walls' tops on the grid (0 elsewhere): each wall's box footprint
    at its yaw, at the height of its top when upright (a wall's roll and pitch are left out:
    the generated walls have none)."""
    out = np.zeros(grid.shape)
    for w in walls:
        (lx, ly, lz), (x, y, z) = w.size, w.xyz
        top = rectangle_points(x, y, lx, ly, np.radians(w.rpy_deg[2]), z + lz / 2)
        np.maximum(out, reduce_to_height(top, grid), out=out)
    return out


def removal_grasp(scene: Scene, b: int, removed=frozenset(), give_way: bool = False):
    """The grasp the oracle takes bag b with once `removed` are gone: its valid grasp
    (Scene.graspable), or None; with `give_way` and nothing left on b, else its least
    obstructed grasp with the pads reaching down as if the neighbours that are not under b
    were pushed aside (Scene.least_obstructed)."""
    g = scene.graspable(b, removed)
    if g is not None or not give_way or set(scene.on_top[b]) - set(removed):
        return g
    return scene.least_obstructed(b, removed, give_way=True)


def oracle_removals(
    scene: Scene, target: int, max_states: int = 20000, give_way: bool = False
) -> list | None:
    """Fewest removals after which the target has a valid grasp (VALIDGRASPOBST on its true
    footprint): BFS over removal sets; a bag can be removed when it has a valid grasp itself
    (VALIDGRASPOBST, with the bags left on top of it counting as obstacles), as NBO's "first
    graspable region along a branch" may be. Returns the sequence of bag indices, or None.

    With `give_way`, the search for when there is no such sequence (tight neighbours, as the
    planners' last resort has it): a bag with no valid grasp but nothing left on it may also
    be taken by its least obstructed grasp (removal_grasp)."""

    def grasp(b, removed):
        return removal_grasp(scene, b, removed, give_way)

    start: frozenset[int] = frozenset()
    if grasp(target, start) is not None:
        return []
    parent: dict[frozenset[int], tuple[frozenset[int], int] | None] = {start: None}
    queue = deque([start])
    while queue and len(parent) < max_states:
        removed = queue.popleft()
        for b in range(len(scene)):
            if b == target or b in removed:
                continue
            nxt = removed | {b}
            if nxt in parent or grasp(b, removed) is None:
                continue
            parent[nxt] = (removed, b)
            if grasp(target, nxt) is not None:
                seq, s = [], nxt
                while (step := parent[s]) is not None:
                    s, bb = step
                    seq.append(bb)
                return seq[::-1]
            queue.append(nxt)
    return None


def oracle_plan(
    bags: dict,
    relation: set,
    target: str,
    bank: GraspFilterBank,
    seg: Segmentation | None = None,
    config: PlannerConfig = PlannerConfig(),
    exclusions: Exclusions | None = None,
    walls=(),
) -> PlanDecision:
    """The first removal of a shortest sequence, with its grasp on the true footprints; the
    region index is the segmentation region that covers most of that bag's footprint."""
    P = "oracle"
    scene = pile_scene(bags, relation, target, bank, exclusions, walls)
    t = scene.names.index(target)
    seq = oracle_removals(scene, t, config.max_oracle_states)
    give_way = seq is None
    if give_way:
        seq = oracle_removals(scene, t, config.max_oracle_states, give_way=True)
    if seq is None:
        return PlanDecision(
            planner=P,
            reason="no removal sequence makes the target graspable, "
            "not even with the neighbours giving way",
        )
    names = [scene.names[k] for k in seq]
    first = seq[0] if seq else t
    grasp = removal_grasp(scene, first, give_way=give_way)
    region = None
    if seg is not None and seg.regions:
        cover = [
            (scene.occ[first] & reduce_to_image(r.points, bank.grid)).sum() for r in seg.regions
        ]
        if max(cover) > 0:
            region = int(np.argmax(cover))
    why = (
        "target graspable"
        if not seq
        else f"first of a shortest removal sequence {names} ({len(seq)} removals)"
    )
    if give_way:
        why += (
            "; no sequence of valid grasps: with least obstructed grasps, the neighbours "
            f"giving way (this one's obstacle response {grasp.obstacle_response:.2f})"
        )
    return PlanDecision(
        planner=P,
        region_index=region,
        bag_name=scene.names[first],
        is_target=(first == t),
        grasp=grasp,
        reason=why,
        truth=TruthDetails(removals=names, min_removals=len(seq)),
        p_WO=reference_point(scene, first, grasp),
        ends_W=bag_ends(scene, first, grasp),
    )


class OraclePlanner(PlannerPorts):
    """The oracle as a planner system (see the module docstring for its ports)."""

    def __init__(
        self,
        target: str,
        config: PlannerConfig,
        gripper: GripperGeometry,
        grid: TableGrid = TableGrid(),
        walls=(),
    ):
        self._target = target
        self._walls = list(walls)
        self._config = config
        self._bank = planner_bank(config, gripper, grid)
        super().__init__(
            "oracle_planner", (("bags", {}), ("on_top", set()), "segmentation", "exclusions")
        )

    def plan(self, context) -> PlanDecision:
        return oracle_plan(
            self.port("bags").Eval(context),
            self.port("on_top").Eval(context),
            self._target,
            self._bank,
            self.optional(context, "segmentation"),
            self._config,
            self.optional(context, "exclusions"),
            self._walls,
        )
