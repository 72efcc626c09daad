"""One retrieval episode: the station, PickAndPlace, a planner and the supervisor, run under one
Simulator, with a Meshcat recording and a JSON log.

Wiring (every port by name):

    station.iiwa.position_measured ----------------> pick_and_place.iiwa.position_measured
    station.gripper.state_measured ----------------> pick_and_place.gripper.state_measured
    pick_and_place.iiwa.position / gripper.position -> station.iiwa.position / gripper.position
    planner.decision ------------------------------> supervisor.decision
    pick_and_place.status -------------------------> supervisor.status
    supervisor.request ----------------------------> pick_and_place.request
    station.body_poses ----------------------------> supervisor.body_poses (ground-truth success check)
    (planner inputs: whatever the planner reads; the scripted one reads station.body_poses)

Perception planners ("nbo", "baseline", "oracle"), all evaluated on demand:

    station.camera.color_image / depth_image / X_WC -> segmenter (Rgb2dSegmenter) -> segmentation
    segmenter.segmentation -> target_estimator (TargetShapeEstimator) -> target_estimate
    segmentation, target_estimate -> nbo_planner / baseline_planner / oracle_planner
        (oracle: + pile_truth (PileTruthFromPoses) <- station.body_poses)
    planner.decision, planner.plan, segmentation, target_estimate,
    station.camera.color_image / label_image / X_WC -> decision_reporter -> decision
        (the chosen region's bag from the label image, for the log only, and a
        DecisionSnapshot for the step figures)

The RgbdSensor renders only when one of its outputs is evaluated, i.e. when the supervisor
pulls "decision" in PLAN mode: no rendering, segmentation or planning while the arm moves
(single_visible, 7.8 s of PICK: 2.0 s CPU with the loop wired vs 1.9 s for the scripted planner
on the same station, 0 segmentations). A failed pick goes back through SETTLE to PLAN, i.e. it is
re-planned from a fresh perception.

Planner interface (issue 5 swaps planners in through PLANNERS): a LeafSystem with an abstract
output port "decision" (systems.pick_and_place.Decision) that is a function of its inputs
(camera images, ...). The supervisor evaluates it only in its PLAN mode, so perception and planning
cost nothing while the arm moves. A planner factory has the signature
    factory(builder, station, handles, scenario, options: dict) -> planner system
and connects the planner's inputs itself.

Frames: W world; G gripper (see systems/pick_and_place.py); B a bag's central cell.
"""

import copy
import enum
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
from pydrake.all import (
    AbstractValue,
    DiagramBuilder,
    LeafSystem,
    Meshcat,
    MeshcatParams,
    MeshcatVisualizer,
    MeshcatVisualizerParams,
    RigidTransform,
    RollPitchYaw,
    Role,
    Simulator,
)

from diagrams.scenario import PILE_X, PILE_Y, Scenario, ScenarioError, in_pile_area
from systems.pick_and_place import (
    ControllerKinematics,
    Decision,
    PickAndPlace,
    PickAndPlaceParams,
    PickRequest,
    PickStatus,
    top_down_grasp,
)

# A bag whose centre is this far outside the pile area counts as removed from the pile, m.
PILE_MARGIN = 0.06

# --------------------------------------------------------------------------------------------
# Ground truth about bags from the plant's body poses (simulator only: the scripted planner and
# the success check use it; the perception-based planners never do).


@dataclass
class BagTruth:
    """A bag as the simulator sees it."""
    name: str
    # Mean of the cell centres in W.
    p_WO: np.ndarray
    # Pose of the central cell B (the cell nearest the mean) in W.
    X_WB: RigidTransform
    # Cell centres in W, (N, 3).
    cells: np.ndarray
    # Size of the bag (length x, width y, thickness z), m.
    size: np.ndarray
    # Pose of every cell C_k in W (cells along the bag's x); None: one cell, X_WB.
    cell_poses: Optional[list] = None

    @property
    def top_z(self) -> float:
        return float(np.max(self.cells[:, 2]) + 0.5 * self.size[2])

    @property
    def bottom_z(self) -> float:
        return float(np.min(self.cells[:, 2]) - 0.5 * self.size[2])

    @property
    def yaw(self) -> float:
        """Heading of the bag's long axis (x of B) in the table plane."""
        x_B = self.X_WB.rotation().matrix()[:, 0]
        return math.atan2(x_B[1], x_B[0])

    @property
    def cell_frames(self) -> list:
        return self.cell_poses if self.cell_poses else [self.X_WB]

    def footprint_samples(self, n: int = 9):
        """Points on the top-down footprint of every cell: (M, 3) in W (cell centre height) and
        the index of the cell each belongs to."""
        frames = self.cell_frames
        lc = self.size[0] / len(frames)
        u = (np.arange(n) + 0.5) / n - 0.5
        gx, gy = np.meshgrid(u * lc, u * self.size[1])
        p_C = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
        pts = [(X.rotation().matrix() @ p_C.T).T + X.translation() for X in frames]
        return np.concatenate(pts), np.repeat(np.arange(len(frames)), len(p_C))


def bag_bodies(plant, scenario: Scenario, handles=None) -> dict:
    """Body indices (into the plant's body_poses) of each bag's cells, by bag name."""
    if handles is not None and getattr(handles, "bag_cells", None):
        if any(not handles.bag_cells[b.name] for b in scenario.bags):
            raise ScenarioError(f"scenario {scenario.name!r}: the scripted planner needs rigid "
                                f"bag cells (bag_model lumped), got {scenario.bag_model!r}")
        return {b.name: [int(c.index()) for c in handles.bag_cells[b.name]]
                for b in scenario.bags}
    out = {}
    for b in scenario.bags:
        if not plant.HasModelInstanceNamed(b.name):
            raise ScenarioError(f"the station has no model instance for bag {b.name!r}")
        inst = plant.GetModelInstanceByName(b.name)
        out[b.name] = [int(i) for i in plant.GetBodyIndices(inst)]
    return out


def bag_truth(name: str, size, body_indices, body_poses) -> BagTruth:
    X = [body_poses[i] for i in body_indices]
    cells = np.array([x.translation() for x in X])
    p = cells.mean(axis=0)
    k = int(np.argmin(np.linalg.norm(cells - p, axis=1)))
    # Order the cells along the bag's length (x of the central cell).
    x_B = X[k].rotation().matrix()[:, 0]
    order = np.argsort((cells - p) @ x_B)
    return BagTruth(name, p, X[k], cells, np.asarray(size, float), [X[i] for i in order])


def on_top_fraction(a: BagTruth, b: BagTruth) -> float:
    """Fraction of a's footprint that lies over b's with a's cell there higher than b's cell
    underneath by more than half a thickness (cell by cell, so draped bags count right)."""
    pts, _ = a.footprint_samples()
    above = np.zeros(len(pts), bool)
    dz = 0.25 * (a.size[2] + b.size[2])
    lc = b.size[0] / len(b.cell_frames)
    for X in b.cell_frames:
        R = X.rotation().matrix()
        p_C = (R.T @ (pts - X.translation()).T).T
        inside = (np.abs(p_C[:, 0]) <= lc / 2) & (np.abs(p_C[:, 1]) <= b.size[1] / 2)
        above |= inside & (pts[:, 2] > X.translation()[2] + dz)
    return float(np.mean(above))


def covering_bags(bags: dict, target: str, min_overlap: float = 0.02) -> list:
    """Names of the bags lying on the target (part of their footprint over it, higher), top
    first."""
    t = bags[target]
    out = [b for n, b in bags.items() if n != target
           and on_top_fraction(b, t) * b.size[0] * b.size[1] >= min_overlap * t.size[0] * t.size[1]]
    return [b.name for b in sorted(out, key=lambda b: -b.top_z)]


def blocking_bags(bags: dict, target: str, min_overlap: float = 0.02) -> list:
    """The bags that must go before the target is free: those covering it, the bags covering
    those, and so on. Ordered so that each bag comes after every bag lying on it (the first one
    has nothing on top), higher bags first among the free ones."""
    on = {n: set(covering_bags(bags, n, min_overlap)) for n in bags}
    need, todo = set(), [target]
    while todo:
        for m in on[todo.pop()]:
            if m not in need and m != target:
                need.add(m)
                todo.append(m)
    order = []
    left = set(need)
    while left:
        free = [n for n in left if not (on[n] & left)] or list(left)  # a cycle: break it
        nxt = max(free, key=lambda n: bags[n].top_z)
        order.append(nxt)
        left.remove(nxt)
    return order


def in_drop_bin(p_W, drop, half_inner: float = 0.14) -> bool:
    return bool(abs(p_W[0] - drop[0]) <= half_inner and abs(p_W[1] - drop[1]) <= half_inner)


def at_place(p_W, place, xy_tol: float = 0.04, z_max: float = 0.06) -> bool:
    """The target's centre within xy_tol of place in the table plane and low enough to rest on
    the table (not hanging in the gripper)."""
    return bool(math.hypot(p_W[0] - place[0], p_W[1] - place[1]) <= xy_tol and p_W[2] <= z_max)


@dataclass
class GraspGeometry:
    """What grasp geometry needs to know of the gripper."""
    # Fingertips beyond G along +z_G, m.
    tip_offset: float
    # Largest jaw opening, m.
    max_opening: float
    # Fingertip height above the support at the grasp, m.
    tip_clearance: float = 0.01
    # Opening in excess of the bag's width before closing, m.
    width_margin: float = 0.02


def bag_grasp(bag: BagTruth, geom: GraspGeometry):
    """Top-down straddle grasp of a bag across its short side (closing along the bag's y):
    returns (X_WG, width). The fingers go down beside the bag until their tips are a little
    above the bag's lowest point."""
    y_B = bag.X_WB.rotation().matrix()[:, 1]
    yaw = math.atan2(y_B[1], y_B[0])
    X_WG = top_down_grasp(bag.p_WO, yaw, bag.bottom_z, geom.tip_offset, geom.tip_clearance)
    width = min(bag.size[1] + geom.width_margin, geom.max_opening)
    return X_WG, float(width)


# --------------------------------------------------------------------------------------------
# The scripted planner (the stand-in for issue 5's planners).


class ScriptedPlanner(LeafSystem):
    """Removes bags in a given order from ground-truth poses, then carries the target to
    scenario.place; removed bags go to scenario.drop.

    remove=None: remove the bags that currently cover the target, and those covering them
    (re-evaluated at every decision), always one with nothing on top, highest first.
    With an order, a bag counts as removed once its centre is outside the pile area.

    Input "body_poses" (the plant's body poses); output "decision" (Decision)."""

    def __init__(self, scenario: Scenario, bodies: dict, geom: GraspGeometry,
                 remove: Optional[list] = None, drop_release_height: float = 0.10,
                 place_release_height: float = 0.01):
        super().__init__()
        self.set_name("planner")
        self._scenario = scenario
        self._bodies = bodies
        self._geom = geom
        self._remove = None if remove is None else list(remove)
        self._drop_h = drop_release_height
        self._place_h = place_release_height
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self.DeclareAbstractOutputPort("decision", lambda: AbstractValue.Make(Decision()),
                                       self._calc, {self._poses.ticket()})

    def bags(self, body_poses) -> dict:
        return {b.name: bag_truth(b.name, b.size, self._bodies[b.name], body_poses)
                for b in self._scenario.bags}

    def decide(self, body_poses) -> Decision:
        s = self._scenario
        bags = self.bags(body_poses)
        target = bags[s.target]
        if at_place(target.p_WO, s.place):
            return Decision(kind="done", what=s.target, reason="the target is at its place")
        if self._remove is None:
            queue = blocking_bags(bags, s.target)
            why = "blocks the target (nothing on top of it; highest first)"
        else:
            queue = [n for n in self._remove if in_pile_area(bags[n].p_WO, PILE_MARGIN)]
            why = "next in the scripted removal order"
        if queue:
            bag, place, h, is_target = bags[queue[0]], s.drop, self._drop_h, False
        else:
            bag, place, h, is_target = target, s.place, self._place_h, True
            why = "the target is uncovered" if self._remove is None else "removals done"
        X_WG, width = bag_grasp(bag, self._geom)
        p_GO = X_WG.inverse().multiply(bag.p_WO)
        # The bag's centre O goes to `place` (drop: above the bin, falling in from
        # release_height higher; place: just above the table, so it settles on the marker).
        request = PickRequest(id=-1, X_WG=X_WG, width=width, place=np.asarray(place, float),
                              p_GO=p_GO, release_height=h, what=bag.name)
        return Decision(kind="pick", what=bag.name, is_target=is_target, request=request,
                        reason=why, info={"covering": covering_bags(bags, s.target),
                                          "blocking": blocking_bags(bags, s.target)})

    def _calc(self, context, output):
        output.set_value(self.decide(self._poses.Eval(context)))


# --------------------------------------------------------------------------------------------
# The supervisor.


class EpisodeMode(enum.IntEnum):
    SETTLE = 0
    PLAN = 1
    PICK = 2
    DONE = 3
    FAILED = 4


@dataclass
class SupervisorParams:
    # Update period, s.
    period: float = 0.05
    # Settling of the pile before the first decision, and between actions, s.
    settle_s: float = 1.0
    between_s: float = 0.4
    # Largest number of pick-and-place actions (each attempt that moved the arm counts).
    max_actions: int = 15
    # Consecutive failed picks (missed / slipped) of the same object before giving up.
    max_retries: int = 2
    # A pick that has not finished after this long is a failure, s.
    pick_timeout_s: float = 40.0
    # The target rests when it moved less than this during the last between_s, m.
    rest_tol: float = 0.005


@dataclass
class EpisodeLog:
    """The supervisor's state and its "log" output."""
    mode: EpisodeMode = EpisodeMode.SETTLE
    t_mode: float = 0.0
    # Settle length of the current SETTLE (the first one is longer).
    settle_s: float = 1.0
    next_id: int = 0
    request: Optional[PickRequest] = None
    decision: Optional[Decision] = None
    # One dict per action (JSON-ready).
    records: list = field(default_factory=list)
    actions: int = 0
    removed: list = field(default_factory=list)
    failures_in_a_row: int = 0
    success: bool = False
    reason: str = ""
    # Target centre at the start of the current SETTLE (rest check).
    p_target_settle: Optional[np.ndarray] = None
    # One JSON-ready dict per decision the planner made (picks and give-ups), in order.
    decisions: list = field(default_factory=list)
    # What each decision saw (DecisionSnapshot, or None), same order (for the step figures).
    snapshots: list = field(default_factory=list)

    @property
    def finished(self) -> bool:
        return self.mode in (EpisodeMode.DONE, EpisodeMode.FAILED)


def pose_record(X: RigidTransform) -> dict:
    return {"xyz": [round(float(v), 5) for v in X.translation()],
            "rpy": [round(float(v), 5) for v in RollPitchYaw(X.rotation()).vector()]}


class Supervisor(LeafSystem):
    """SETTLE -> PLAN -> PICK -> SETTLE -> PLAN ... -> DONE / FAILED.

    Inputs "decision" (Decision, read only in PLAN), "status" (PickStatus), "body_poses"
    (ground truth, only for the success check). Outputs "request" (PickRequest; id -1 before the first) and
    "log" (EpisodeLog)."""

    def __init__(self, target_bodies: list, place, params: SupervisorParams = SupervisorParams()):
        super().__init__()
        self.set_name("supervisor")
        self._target_bodies = list(target_bodies)
        self._place = np.asarray(place, float)
        self._p = params
        self._decision = self.DeclareAbstractInputPort("decision", AbstractValue.Make(Decision()))
        self._status = self.DeclareAbstractInputPort("status", AbstractValue.Make(PickStatus()))
        self._poses = self.DeclareAbstractInputPort(
            "body_poses", AbstractValue.Make([RigidTransform()]))
        self._state = self.DeclareAbstractState(
            AbstractValue.Make(EpisodeLog(settle_s=params.settle_s)))
        self.DeclareAbstractOutputPort(
            "request", lambda: AbstractValue.Make(PickRequest()),
            lambda c, o: o.set_value(c.get_abstract_state(0).get_value().request
                                     or PickRequest()),
            {self.abstract_state_ticket(self._state)})
        self.DeclareAbstractOutputPort(
            "log", lambda: AbstractValue.Make(EpisodeLog()),
            lambda c, o: o.set_value(c.get_abstract_state(0).get_value()),
            {self.abstract_state_ticket(self._state)})
        self.DeclarePeriodicUnrestrictedUpdateEvent(params.period, 0.0, self._update)

    def _p_target(self, context) -> np.ndarray:
        poses = self._poses.Eval(context)
        return np.mean([poses[i].translation() for i in self._target_bodies], axis=0)

    def _update(self, context, state):
        old = context.get_abstract_state(0).get_value()
        if old.finished:
            return
        e = copy.copy(old)
        e.records = list(old.records)
        e.removed = list(old.removed)
        e.decisions = list(old.decisions)
        e.snapshots = list(old.snapshots)
        t, p = context.get_time(), self._p

        def enter(mode, settle_s=None):
            e.mode, e.t_mode = mode, t
            if mode == EpisodeMode.SETTLE:
                e.settle_s = p.between_s if settle_s is None else settle_s
                e.p_target_settle = self._p_target(context)

        if e.mode == EpisodeMode.SETTLE:
            if e.p_target_settle is None:
                e.p_target_settle = self._p_target(context)
            if t - e.t_mode >= e.settle_s:
                enter(EpisodeMode.PLAN)
        elif e.mode == EpisodeMode.PLAN:
            p_target = self._p_target(context)
            moved = np.linalg.norm(p_target - e.p_target_settle)
            if at_place(p_target, self._place) and moved <= p.rest_tol:
                e.success, e.reason = True, "the target rests at its place"
                enter(EpisodeMode.DONE)
            elif at_place(p_target, self._place):
                enter(EpisodeMode.SETTLE)  # still moving: look again shortly
            elif e.actions >= p.max_actions:
                e.reason = f"max_actions ({p.max_actions}) reached"
                enter(EpisodeMode.FAILED)
            else:
                d = self._decision.Eval(context)
                e.decision = d
                self._note_decision(e, d, t)
                if d.kind != "pick" or d.request is None:
                    e.reason = (f"planner: {d.reason}" if d.kind == "give_up" else
                                f"planner says {d.kind!r} ({d.reason}) but the target is not "
                                f"at its place")
                    enter(EpisodeMode.FAILED)
                else:
                    e.next_id += 1
                    e.request = copy.copy(d.request)
                    e.request.id = e.next_id
                    enter(EpisodeMode.PICK)
        elif e.mode == EpisodeMode.PICK:
            st = self._status.Eval(context)
            if st.request_id == e.request.id and st.finished:
                self._book(e, st)
            elif t - e.t_mode > p.pick_timeout_s:
                e.reason = f"pick of {e.decision.what} timed out after {p.pick_timeout_s} s"
                enter(EpisodeMode.FAILED)
            else:
                return
            if e.mode == EpisodeMode.PICK:
                if st.outcome == "unreachable":
                    e.reason = f"{e.decision.what}: unreachable ({st.detail})"
                    enter(EpisodeMode.FAILED)
                elif e.failures_in_a_row > p.max_retries:
                    e.reason = (f"{e.decision.what}: {st.outcome} {e.failures_in_a_row} times "
                                f"in a row")
                    enter(EpisodeMode.FAILED)
                else:
                    enter(EpisodeMode.SETTLE)
        else:
            return
        state.get_mutable_abstract_state(0).set_value(e)

    @staticmethod
    def _note_decision(e: EpisodeLog, d: Decision, t: float) -> None:
        info = d.info or {}
        e.decisions.append({
            "decision": len(e.decisions) + 1,
            "t": round(t, 3),
            "kind": d.kind,
            "what": d.what,
            "is_target": d.is_target,
            "region": info.get("region"),
            "bag": info.get("bag"),
            "bag_by_label": info.get("bag_by_label"),
            "grasp": info.get("grasp"),
            "branch": info.get("branch"),
            "overlaps_cm2": info.get("overlaps_cm2"),
            "reason": d.reason,
        })
        e.snapshots.append(getattr(d, "snapshot", None))

    def _book(self, e: EpisodeLog, st: PickStatus) -> None:
        d = e.decision
        moved = st.outcome != "unreachable"
        if moved:
            e.actions += 1
        if st.outcome == "done":
            e.failures_in_a_row = 0
            if not d.is_target:
                e.removed.append(d.what)
        elif moved:
            e.failures_in_a_row += 1
        info = d.info or {}
        e.records.append({
            "action": e.actions if moved else None,
            "decision": len(e.decisions),
            "what": d.what,
            "region": info.get("region"),
            "bag": info.get("bag"),
            "bag_by_label": info.get("bag_by_label"),
            "branch": info.get("branch"),
            "overlaps_cm2": info.get("overlaps_cm2"),
            "is_target": d.is_target,
            "reason": d.reason,
            "grasp": pose_record(d.request.X_WG),
            "width": round(float(d.request.width), 4),
            "place": [round(float(v), 4) for v in d.request.place],
            "outcome": st.outcome,
            "detail": st.detail,
            "closed_width": None if math.isnan(st.closed_width) else round(st.closed_width, 4),
            "t_start": round(st.t_start, 3),
            "t_end": round(st.t_end, 3),
            "phases": {k: round(v, 3) for k, v in st.phases.items()},
            "info": d.info,
        })


# --------------------------------------------------------------------------------------------
# Perception-based planners: camera -> Rgb2dSegmenter -> TargetShapeEstimator -> planner, and
# the decision reporter that names the chosen bag from the label image (logging only) and
# keeps what the decision saw for the step figures.


@dataclass
class DecisionSnapshot:
    """What one decision saw, captured when the supervisor pulled "decision" (the figures are
    drawn after the simulation from it: systems/step_figures.py)."""
    # Simulated time of the decision, s.
    t: float = 0.0
    # Camera image (H, W, 3) uint8 and the camera model: pose X_WC (4x4) and (fx, fy, cx, cy).
    rgb: Optional[np.ndarray] = None
    X_WC: Optional[np.ndarray] = None
    intrinsics: tuple = (0.0, 0.0, 0.0, 0.0)
    # (H, W) int32 region indices (-1 background) and each region's name, or None (scripted).
    region_image: Optional[np.ndarray] = None
    region_names: list = field(default_factory=list)
    target_index: Optional[int] = None
    # T_e: outline (or points) in W, (M, 3); empty when not estimated.
    target_estimate_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # *BBox and the chosen grasp's box: (4, 3) corners in W, or None.
    best_bbox_W: Optional[np.ndarray] = None
    grasp_box_W: Optional[np.ndarray] = None
    # TOPADJACENTREGION's compared points of the pairs drawn, (N, 3) in W.
    compared_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # Mask (H, W) of the selected region (or of the chosen bag, scripted planner).
    selected_mask: Optional[np.ndarray] = None
    # Title lines.
    title: str = ""


@dataclass
class ObservedDecision(Decision):
    """A Decision with the snapshot of what it saw (None when snapshots are off)."""
    snapshot: Optional[DecisionSnapshot] = None


def bags_of_regions(region_image: np.ndarray, n_regions: int, label_image: np.ndarray,
                    bag_labels: dict) -> list:
    """For every region, (bag name, fraction of its pixels showing that bag) from the camera's
    label image (simulator ground truth, for logs only); (None, 0.0) for a region on no bag."""
    lab = np.asarray(label_image)
    if lab.ndim == 3:
        lab = lab[:, :, 0]
    names = list(bag_labels)
    lut = np.full(int(max(bag_labels.values())) + 2, len(names), dtype=np.int64)
    for k, n in enumerate(names):
        lut[int(bag_labels[n])] = k
    bag_idx = np.where((lab >= 0) & (lab < len(lut) - 1), lut[np.clip(lab, 0, len(lut) - 1)],
                       len(names))
    sel = region_image >= 0
    counts = np.bincount(region_image[sel].astype(np.int64) * (len(names) + 1) + bag_idx[sel],
                         minlength=n_regions * (len(names) + 1)).reshape(n_regions, -1)
    out = []
    for r in range(n_regions):
        total = counts[r].sum()
        k = int(np.argmax(counts[r, :len(names)])) if len(names) else 0
        if total == 0 or not len(names) or counts[r, k] == 0:
            out.append((None, 0.0))
        else:
            out.append((names[k], round(float(counts[r, k] / total), 3)))
    return out


def _box_W(grasp) -> Optional[np.ndarray]:
    if grasp is None:
        return None
    c = np.asarray(grasp.corners_W, float)
    return np.column_stack([c, np.full(len(c), float(grasp.z_top))])


class DecisionReporter(LeafSystem):
    """Passes the planner's decision on to the supervisor ("decision", an ObservedDecision),
    with the chosen region matched to a bag by the camera's label image (ground truth, written
    to the log only: the planner never sees it) and, when snapshots are on, what the decision
    saw for the Fig. 4 step figures. Everything is computed on demand: only when the
    supervisor pulls "decision" (in its PLAN mode) do the camera render and the planner run.

    Inputs: "planner_decision" (Decision), "color_image", "label_image", "X_WC"; optional
    (perception planners): "plan" (systems.planner.PlanDecision), "segmentation",
    "target_estimate". Output: "decision"."""

    def __init__(self, bag_labels: dict, intrinsics: tuple, perception: bool,
                 snapshots: bool = True):
        super().__init__()
        from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U
        self.set_name("decision_reporter")
        self._bag_labels = dict(bag_labels)
        self._intrinsics = tuple(float(v) for v in intrinsics)
        self._perception = perception
        self._snapshots = snapshots
        self._decision = self.DeclareAbstractInputPort("planner_decision",
                                                       AbstractValue.Make(Decision()))
        self._color = self.DeclareAbstractInputPort("color_image",
                                                    AbstractValue.Make(ImageRgba8U()))
        self._label = self.DeclareAbstractInputPort("label_image",
                                                    AbstractValue.Make(ImageLabel16I()))
        self._X_WC = self.DeclareAbstractInputPort("X_WC", AbstractValue.Make(RigidTransform()))
        if perception:
            from systems.perception import Segmentation
            from systems.planner import PlanDecision
            from systems.registration import TargetEstimate
            self._plan = self.DeclareAbstractInputPort("plan", AbstractValue.Make(PlanDecision()))
            self._seg = self.DeclareAbstractInputPort("segmentation",
                                                      AbstractValue.Make(Segmentation()))
            self._te = self.DeclareAbstractInputPort("target_estimate",
                                                     AbstractValue.Make(TargetEstimate()))
        self.DeclareAbstractOutputPort("decision", lambda: AbstractValue.Make(ObservedDecision()),
                                       self._calc, {self.all_input_ports_ticket()})

    def _calc(self, context, output):
        t0 = time.perf_counter()
        d = self._decision.Eval(context)  # renders, segments, estimates, plans as needed
        t_plan = time.perf_counter() - t0
        label = self._label.Eval(context).data
        info = dict(d.info or {})
        info["planner_what"] = d.what
        timing = {"decide_ms": round(1e3 * t_plan, 1)}
        what = d.what
        snap = DecisionSnapshot(t=context.get_time(), intrinsics=self._intrinsics) \
            if self._snapshots else None
        if self._perception:
            plan = self._plan.Eval(context)
            seg = self._seg.Eval(context)
            timing["segmentation_ms"] = round(float(seg.elapsed_ms), 1)
            n = len(seg.regions)
            bags = (bags_of_regions(seg.region_image, n, label, self._bag_labels)
                    if n and seg.region_image is not None else [])
            info["region_bags"] = {str(k): b for k, (b, _) in enumerate(bags)}
            info["n_regions"] = n
            info["target_region"] = seg.target_index
            info["on_top"] = {str(k): [int(v) for v in vs] for k, vs in (seg.on_top or {}).items()}
            r = plan.region_index
            if r is not None and 0 <= r < len(bags):
                info["bag_by_label"], info["bag_by_label_fraction"] = bags[r]
                if bags[r][0] is not None:
                    what = bags[r][0]
            # T_e: the planner evaluated it when it needed it (NBO's Eq. 1 path: then it is
            # cached and free here); for the figure it is also computed whenever the target is
            # seen and not taken at once.
            te = None
            if seg.target_index is not None and not plan.is_target and (
                    self._snapshots or plan.best_bbox is not None or plan.tree):
                te = self._te.Eval(context)
                timing["registration_ms"] = round(float(te.elapsed_ms), 1)
                info["target_estimate"] = te.method
            if snap is not None:
                snap.region_image = seg.region_image
                snap.region_names = [
                    f"{k}:{reg.color_name or '?'}" for k, reg in enumerate(seg.regions)]
                snap.target_index = seg.target_index
                if te is not None:
                    pts = te.outline if len(te.outline) else te.points
                    snap.target_estimate_W = np.asarray(pts, float).reshape(-1, 3)
                snap.best_bbox_W = _box_W(plan.best_bbox)
                snap.grasp_box_W = _box_W(plan.grasp)
                pairs = [(p, a) for a, p in plan.tree if p is not None]
                if not pairs:
                    focus = {k for k in (seg.target_index, r) if k is not None}
                    pairs = [ik for ik in (seg.compared_points or {}) if ik[0] in focus]
                pts = [np.asarray(q, float).reshape(-1, 3)
                       for ik in pairs for q in (seg.compared_points or {}).get(ik, ())]
                if pts:
                    snap.compared_W = np.concatenate(pts)
                if r is not None and 0 <= r < n:
                    snap.selected_mask = seg.regions[r].mask
        else:
            info["bag_by_label"] = d.what if d.what in self._bag_labels else None
            if snap is not None and d.what in self._bag_labels:
                lab = label[:, :, 0] if label.ndim == 3 else label
                snap.selected_mask = lab == int(self._bag_labels[d.what])
        timing["total_ms"] = round(1e3 * (time.perf_counter() - t0), 1)
        info["timing_ms"] = timing
        if snap is not None:
            snap.rgb = np.array(self._color.Eval(context).data[:, :, :3])
            snap.X_WC = self._X_WC.Eval(context).GetAsMatrix4()
            snap.title = f"{d.kind} {what}: {d.reason}"
        output.set_value(ObservedDecision(kind=d.kind, what=what, is_target=d.is_target,
                                          request=d.request, reason=d.reason, info=info,
                                          snapshot=snap))


def _connect_reporter(builder, station, handles, scenario, planner_sys, options,
                      perception=None):
    from systems.perception import intrinsics
    cam = scenario.camera
    rep = builder.AddSystem(DecisionReporter(
        handles.bag_labels, intrinsics(cam.width, cam.height, cam.fov_y_deg),
        perception is not None, options.get("snapshots", True)))
    builder.Connect(planner_sys.GetOutputPort("decision"), rep.GetInputPort("planner_decision"))
    builder.Connect(station.GetOutputPort("camera.color_image"), rep.GetInputPort("color_image"))
    builder.Connect(station.GetOutputPort("camera.label_image"), rep.GetInputPort("label_image"))
    builder.Connect(station.GetOutputPort("camera.X_WC"), rep.GetInputPort("X_WC"))
    if perception is not None:
        seg, est = perception
        builder.Connect(planner_sys.GetOutputPort("plan"), rep.GetInputPort("plan"))
        builder.Connect(seg.GetOutputPort("segmentation"), rep.GetInputPort("segmentation"))
        builder.Connect(est.GetOutputPort("target_estimate"),
                        rep.GetInputPort("target_estimate"))
    rep.planner = planner_sys
    return rep


def _perception(builder, station, scenario, options):
    """Camera ports -> Rgb2dSegmenter (the scenario's bag colors, the target's color) ->
    TargetShapeEstimator (template from the target bag's size)."""
    from systems.perception import Rgb2dSegmenter, config_from_scenario
    from systems.registration import TargetShapeEstimator
    seg = builder.AddSystem(Rgb2dSegmenter(
        config_from_scenario(scenario, **options.get("segmenter", {}))))
    seg.set_name("segmenter")
    est = builder.AddSystem(TargetShapeEstimator(bag_size=list(scenario.target_bag.size)))
    est.set_name("target_estimator")
    builder.Connect(station.GetOutputPort("camera.color_image"), seg.GetInputPort("color_image"))
    builder.Connect(station.GetOutputPort("camera.depth_image"), seg.GetInputPort("depth_image"))
    builder.Connect(station.GetOutputPort("camera.X_WC"), seg.GetInputPort("X_WC"))
    builder.Connect(seg.GetOutputPort("segmentation"), est.GetInputPort("segmentation"))
    return seg, est


def _perception_planner_factory(kind: str, **config_overrides):
    """Factory of a perception planner; config_overrides: PlannerConfig fields (over
    options["planner_config"] or the defaults)."""
    def factory(builder, station, handles, scenario, options):
        from systems import planner as planner_module
        if not station.HasOutputPort("camera.color_image"):
            raise ScenarioError(f"planner {kind!r} needs the camera (StationConfig.render)")
        seg, est = _perception(builder, station, scenario, options)
        cfg = options.get("planner_config") or planner_module.PlannerConfig()
        cfg = copy.deepcopy(cfg)
        for k, v in config_overrides.items():
            setattr(cfg, k, v)
        cfg.place, cfg.drop = list(scenario.place), list(scenario.drop)
        cls = {"nbo": planner_module.NextBestOption, "baseline": planner_module.BaselinePlanner,
               "oracle": planner_module.OraclePlanner}[kind]
        planner_sys = builder.AddSystem(cls(config=cfg))
        builder.Connect(seg.GetOutputPort("segmentation"),
                        planner_sys.GetInputPort("segmentation"))
        builder.Connect(est.GetOutputPort("target_estimate"),
                        planner_sys.GetInputPort("target_estimate"))
        if kind == "oracle":
            truth = builder.AddSystem(planner_module.PileTruthFromPoses(
                bag_bodies(handles.plant, scenario, handles),
                {b.name: list(b.size) for b in scenario.bags}, scenario.target))
            builder.Connect(station.GetOutputPort("body_poses"), truth.GetInputPort("body_poses"))
            builder.Connect(truth.GetOutputPort("ground_truth"),
                            planner_sys.GetInputPort("ground_truth"))
        return _connect_reporter(builder, station, handles, scenario, planner_sys, options,
                                 (seg, est))
    return factory


# --------------------------------------------------------------------------------------------
# Building and running.


def _scripted_factory(builder, station, handles, scenario, options):
    geom = options["grasp_geometry"]
    planner = builder.AddSystem(ScriptedPlanner(
        scenario, bag_bodies(handles.plant, scenario, handles), geom,
        remove=options.get("remove")))
    builder.Connect(station.GetOutputPort("body_poses"), planner.GetInputPort("body_poses"))
    if not station.HasOutputPort("camera.color_image"):
        return planner
    return _connect_reporter(builder, station, handles, scenario, planner, options)


# Planner name -> factory(builder, station, handles, scenario, options) -> planner system
# (with an output "decision"). The perception planners: camera -> Rgb2dSegmenter ->
# TargetShapeEstimator -> planner -> DecisionReporter. "nbo_removals": NBO with *BBox chosen by
# the number of regions to clear (PlannerConfig.bbox_cost "removals") instead of Eq. 2's area.
PLANNERS: dict = {"scripted": _scripted_factory,
                  "nbo": _perception_planner_factory("nbo"),
                  "nbo_removals": _perception_planner_factory("nbo", bbox_cost="removals"),
                  "baseline": _perception_planner_factory("baseline"),
                  "oracle": _perception_planner_factory("oracle")}


@dataclass
class Episode:
    diagram: object
    handles: object
    station: object
    pick_and_place: PickAndPlace
    planner: object
    supervisor: Supervisor
    meshcat: Optional[object]
    visualizer: Optional[object]


def _robot():
    """The robot models the station uses (one place for their names)."""
    from models import robot
    return robot


def check_remove(scenario: Scenario, remove: list) -> None:
    """Raises ScenarioError (one line) if `remove` names an unknown bag, the target, or a bag
    twice."""
    names = [b.name for b in scenario.bags]
    for i, n in enumerate(remove):
        if n not in names:
            raise ScenarioError(f"--remove: {n!r} names no bag of scenario "
                                f"{scenario.name!r}; bags: {', '.join(names)}")
        if n == scenario.target:
            raise ScenarioError(f"--remove: {n!r} is the target; it is retrieved last anyway")
        if n in remove[:i]:
            raise ScenarioError(f"--remove: {n!r} is listed twice")


def build_episode(scenario: Scenario, planner: str = "scripted", remove: Optional[list] = None,
                  meshcat=None, station_config=None,
                  supervisor_params: SupervisorParams = SupervisorParams(),
                  pnp_params: PickAndPlaceParams = PickAndPlaceParams(),
                  planner_options: Optional[dict] = None) -> Episode:
    from diagrams import station as station_module

    if planner not in PLANNERS:
        raise ScenarioError(f"unknown planner {planner!r}; allowed: {', '.join(PLANNERS)}")
    check_remove(scenario, remove or [])
    robot = _robot()
    cfg = station_config if station_config is not None else station_module.StationConfig()
    handles = station_module.MakeStation(scenario, cfg)

    builder = DiagramBuilder()
    station = builder.AddSystem(handles.diagram)

    ctrl = handles.controller_plant
    kin = ControllerKinematics(ctrl, ctrl.GetModelInstanceByName(robot.IIWA_MODEL_NAME),
                               ctrl.GetFrameByName("gripper_tcp"))
    pnp = builder.AddSystem(PickAndPlace(kin, robot.IIWA_HOME_Q, pnp_params))
    options = dict(planner_options or {})
    options.setdefault("remove", remove)
    options.setdefault("grasp_geometry", GraspGeometry(robot.GRIPPER_TIP_OFFSET,
                                                       robot.GRIPPER.max_opening))
    plan_sys = PLANNERS[planner](builder, station, handles, scenario, options)
    target_bodies = bag_bodies(handles.plant, scenario, handles)[scenario.target]
    sup = builder.AddSystem(Supervisor(target_bodies, scenario.place, supervisor_params))

    builder.Connect(station.GetOutputPort("iiwa.position_measured"),
                    pnp.GetInputPort("iiwa.position_measured"))
    builder.Connect(station.GetOutputPort("gripper.state_measured"),
                    pnp.GetInputPort("gripper.state_measured"))
    builder.Connect(pnp.GetOutputPort("iiwa.position"), station.GetInputPort("iiwa.position"))
    builder.Connect(pnp.GetOutputPort("gripper.position"),
                    station.GetInputPort("gripper.position"))
    builder.Connect(plan_sys.GetOutputPort("decision"), sup.GetInputPort("decision"))
    builder.Connect(pnp.GetOutputPort("status"), sup.GetInputPort("status"))
    builder.Connect(station.GetOutputPort("body_poses"), sup.GetInputPort("body_poses"))
    builder.Connect(sup.GetOutputPort("request"), pnp.GetInputPort("request"))

    visualizer = None
    if meshcat is not None:
        visualizer = MeshcatVisualizer.AddToBuilder(
            builder, station.GetOutputPort("query_object"), meshcat,
            MeshcatVisualizerParams(publish_period=1 / 25, role=Role.kIllustration))
    diagram = builder.Build()
    diagram.set_name("episode")
    return Episode(diagram, handles, station, pnp, plan_sys, sup, meshcat, visualizer)


def _free_port(start: int = 7100) -> int:
    import socket
    for port in range(start, start + 200):
        with socket.socket() as s:
            try:
                s.bind(("localhost", port))
                return port
            except OSError:
                continue
    raise RuntimeError("no free local port for Meshcat")


def run_episode(scenario: Scenario, planner: str = "scripted", remove: Optional[list] = None,
                out_dir="runs/episode", seed: Optional[int] = None, record: bool = True,
                progress: bool = True, max_actions: int = 15, max_sim_time: Optional[float] = None,
                station_config=None, planner_options: Optional[dict] = None,
                verbose: bool = True, trial: Optional[int] = None,
                figures: bool = True) -> dict:
    """Builds and runs one episode; writes out_dir/episode.json (and recording.html when
    record) and returns the episode.json dict. `seed` and `trial` are recorded only (the
    scenario is used as given: perturb it with diagrams.scenario.perturbed for trials).

    "actions" counts every pick-and-place attempt that moved the arm (the target's own and
    failed ones included); "removed" lists the non-target bags picked with outcome "done";
    "decisions" has one entry per planner decision (region, bag, grasp, branch, overlaps,
    reason). figures: one PNG per decision, out_dir/decision_<k>.png (paper Fig. 4 columns),
    drawn after the simulation from what each decision saw."""
    from tqdm import tqdm

    t_wall = time.time()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=_free_port())) if record else None
    sp = SupervisorParams(max_actions=max_actions)
    planner_options = dict(planner_options or {})
    planner_options.setdefault("snapshots", figures)
    ep = build_episode(scenario, planner, remove, meshcat, station_config, sp,
                       planner_options=planner_options)
    simulator = Simulator(ep.diagram)
    simulator.set_target_realtime_rate(0.0)
    context = simulator.get_mutable_context()
    sup_context = ep.supervisor.GetMyContextFromRoot(context)
    if max_sim_time is None:
        max_sim_time = sp.settle_s + 14.0 * max_actions
    if meshcat is not None:
        ep.visualizer.StartRecording(set_transforms_while_recording=False)
    simulator.Initialize()
    chunk = 0.25
    bar = tqdm(total=round(max_sim_time, 1), unit="sim s", disable=not progress,
               bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}<{remaining}]{postfix}")
    log = ep.supervisor.GetOutputPort("log").Eval(sup_context)
    while context.get_time() < max_sim_time - 1e-9:
        t0 = context.get_time()
        simulator.AdvanceTo(min(t0 + chunk, max_sim_time))
        bar.update(context.get_time() - t0)
        log = ep.supervisor.GetOutputPort("log").Eval(sup_context)
        bar.set_postfix_str(f"{log.mode.name} actions={log.actions}", refresh=False)
        if log.finished:
            break
    sim_time = context.get_time()
    bar.total = round(sim_time, 1)  # ended early (or at the limit): show the bar complete
    bar.n = bar.total
    bar.refresh()
    bar.close()
    reason = log.reason if log.finished else f"simulated time limit ({max_sim_time:.0f} s) reached"

    plant = ep.handles.plant
    plant_context = plant.GetMyContextFromRoot(context)
    poses = plant.get_body_poses_output_port().Eval(plant_context)
    bodies = bag_bodies(plant, scenario, ep.handles)
    final = {b.name: bag_truth(b.name, b.size, bodies[b.name], poses) for b in scenario.bags}
    result = {
        "scenario": scenario.name,
        "planner": planner,
        "seed": int(scenario.seed if seed is None else seed),
        "trial": trial,
        "success": bool(log.success),
        "actions": int(log.actions),
        "removed": list(log.removed),
        "target": scenario.target,
        "sim_time_s": round(sim_time, 3),
        "wall_time_s": None,
        "reason": reason,
        "remove_order": None if remove is None else list(remove),
        "removed_in_drop_bin": {n: in_drop_bin(final[n].p_WO, scenario.drop)
                                for n in log.removed},
        "final_positions": {n: [round(float(v), 4) for v in b.p_WO] for n, b in final.items()},
        "decisions": log.decisions,
        "records": log.records,
        "figures": [],
    }
    if meshcat is not None:
        ep.visualizer.StopRecording()
        ep.visualizer.PublishRecording()
        (out / "recording.html").write_text(meshcat.StaticHtml())
    if figures:
        from systems.step_figures import draw_steps
        m = 0.08  # the pile area and a margin: the same view in every step figure
        area = ((PILE_X[0] - m, PILE_X[1] + m), (PILE_Y[0] - m, PILE_Y[1] + m))
        result["figures"] = [Path(f).name
                             for f in draw_steps(log.snapshots, log.decisions, out, area)]
    result["wall_time_s"] = round(time.time() - t_wall, 2)
    (out / "episode.json").write_text(json.dumps(result, indent=2))
    if verbose:
        print(f"episode {scenario.name}: success={result['success']} actions={result['actions']} "
              f"removed={result['removed']} sim {result['sim_time_s']:.1f} s, "
              f"wall {result['wall_time_s']:.1f} s ({reason})")
        print(f"log:    {out / 'episode.json'}")
        if meshcat is not None:
            print(f"replay: {out / 'recording.html'} (open it in a browser)")
        if result["figures"]:
            print(f"step figures: {out}/decision_<k>.png ({len(result['figures'])}: "
                  f"{', '.join(result['figures'])})")
    return result
