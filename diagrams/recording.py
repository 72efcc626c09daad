"""What an episode leaves behind: episode.json, one step figure per decision and a Meshcat replay.

All of it is a side branch of the episode diagram: the EpisodeRecorder observes, and nothing in
the control path reads anything it makes. When the supervisor is about to decide (its
"awaiting_decision" output), the recorder evaluates the planner's "decision" itself, at the same
instant, so the supervisor's update that follows reads it from the cache; alongside it keeps
what the decision saw (camera image, segmentation, target estimate) and what only the simulator
knows (the bags' states, the label image that names the bag of the chosen region).

After the simulation, `episode_result` turns the supervisor's final state and the recorder's
captures into the episode.json dict and `write_figures` draws the captures
(diagrams/step_figures); diagrams/replay.py writes the Meshcat replay, the captures drawn in it.

Frames: W world; C camera; G gripper (models/robot.py).
"""

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageLabel16I, ImageRgba8U

from pile_retrieval.diagrams.scenario import scenario_to_dict
from pile_retrieval.diagrams.step_figures import DecisionSnapshot, draw_steps
from pile_retrieval.models.world import PILE_X, PILE_Y
from pile_retrieval.systems.plan_types import NboDetails, PlanDecision, TaskDetails, TruthDetails
from pile_retrieval.systems.push_planning import measured_displacement
from pile_retrieval.systems.push_types import PushDecision
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.supervisor import EpisodeMode
from pile_retrieval.systems.table_grid import TableGrid
from pile_retrieval.truth import relations
from pile_retrieval.truth.scoring import regions_to_bags


@dataclass
class Capture:
    """What the recorder saw at one decision."""

    t: float
    decision: PlanDecision
    # Wall time of evaluating the decision (render, perception, planning), ms.
    decide_ms: float
    # The simulator's bag states and on-top relation then (truth).
    bags: dict
    on_top: set
    rgb: np.ndarray | None = None
    X_WC: np.ndarray | None = None
    label: np.ndarray | None = None
    segmentation: Segmentation | None = None
    target_estimate: TargetEstimate | None = None


class EpisodeRecorder(LeafSystem):
    """Observes the episode (see the module docstring). Inputs: "awaiting_decision", "decision"
    (the planner's), "bags" and "on_top" (truth); when connected, "color_image", "label_image",
    "X_WC", "segmentation", "target_estimate". It keeps its captures in `captures` (a record of
    the run, like a Meshcat recording; no state of the simulation)."""

    def __init__(self, period: float, estimate_for_figures: bool = True):
        super().__init__()
        self.set_name("recorder")
        self._estimate_for_figures = estimate_for_figures
        self.captures: list = []
        port = self.DeclareAbstractInputPort
        self._awaiting = port(name="awaiting_decision", model_value=AbstractValue.Make(False))
        self._decision = port(name="decision", model_value=AbstractValue.Make(PlanDecision()))
        self._bags = port(name="bags", model_value=AbstractValue.Make({}))
        self._on_top = port(name="on_top", model_value=AbstractValue.Make(set()))
        self._color = port(name="color_image", model_value=AbstractValue.Make(ImageRgba8U()))
        self._label = port(name="label_image", model_value=AbstractValue.Make(ImageLabel16I()))
        self._X_WC = port(name="X_WC", model_value=AbstractValue.Make(RigidTransform()))
        self._seg = port(name="segmentation", model_value=AbstractValue.Make(Segmentation()))
        self._te = port(name="target_estimate", model_value=AbstractValue.Make(TargetEstimate()))
        self.DeclarePeriodicPublishEvent(period_sec=period, offset_sec=0.0, publish=self._publish)
        self.DeclareForcedPublishEvent(publish=self._publish)

    def _optional(self, port, context):
        return port.Eval(context) if port.HasValue(context) else None

    def _publish(self, context):
        if not self._awaiting.Eval(context):
            return
        t0 = time.perf_counter()
        d = self._decision.Eval(context)
        cap = Capture(
            t=context.get_time(),
            decision=d,
            decide_ms=1e3 * (time.perf_counter() - t0),
            bags=self._bags.Eval(context),
            on_top=self._on_top.Eval(context),
        )
        color = self._optional(self._color, context)
        if color is not None:
            cap.rgb = np.array(color.data[:, :, :3])
            cap.label = np.array(self._label.Eval(context).data[:, :, 0])
            cap.X_WC = self._X_WC.Eval(context).GetAsMatrix4()
        cap.segmentation = self._optional(self._seg, context)
        seg = cap.segmentation
        # T_e: read when the planner computed it (a cache hit), or for the figures. HasValue
        # evaluates the port, and so the estimate (a registration of up to seconds): it is
        # asked last, when the estimate is wanted.
        if (
            seg is not None
            and seg.target_index is not None
            and (
                _estimate_method(d) is not None or (self._estimate_for_figures and not d.is_target)
            )
            and self._te.HasValue(context)
        ):
            cap.target_estimate = self._te.Eval(context)
        if self.captures and self.captures[-1].t == cap.t:
            self.captures[-1] = cap  # the same instant published twice (forced + periodic)
        else:
            self.captures.append(cap)

    def capture_at(self, t: float) -> Capture | None:
        return next((c for c in self.captures if abs(c.t - t) < 1e-9), None)


def add_recorder(
    builder, station, supervisor, planner, monitor, perception, figures: bool, X_WC=None
):
    """An EpisodeRecorder on the supervisor's "awaiting_decision", the planner's decision, the
    pile monitor's truth, the camera (when rendered) and perception (when present). X_WC: the
    output port of the camera pose the robot's systems read (camera_pose.X_WC), or None for
    the station's "camera.X_WC"."""
    rec = builder.AddSystem(EpisodeRecorder(supervisor.period, figures))
    builder.Connect(
        supervisor.GetOutputPort("awaiting_decision"), rec.GetInputPort("awaiting_decision")
    )
    builder.Connect(planner.GetOutputPort("decision"), rec.GetInputPort("decision"))
    for port in ("bags", "on_top"):
        builder.Connect(monitor.GetOutputPort(port), rec.GetInputPort(port))
    if station.HasOutputPort("camera.color_image"):
        for port in ("color_image", "label_image"):
            builder.Connect(station.GetOutputPort(f"camera.{port}"), rec.GetInputPort(port))
        pose = station.GetOutputPort("camera.X_WC") if X_WC is None else X_WC
        builder.Connect(pose, rec.GetInputPort("X_WC"))
    if perception is not None:
        builder.Connect(
            perception[0].GetOutputPort("segmentation"), rec.GetInputPort("segmentation")
        )
        builder.Connect(
            perception[1].GetOutputPort("target_estimate"), rec.GetInputPort("target_estimate")
        )
    return rec


# ---------------------------------------------------------------------------------------------
# episode.json


def pose_record(X: RigidTransform) -> dict:
    return {
        "xyz": [round(float(v), 5) for v in X.translation()],
        "rpy": [round(float(v), 5) for v in RollPitchYaw(X.rotation()).vector()],
    }


def _truth_bag(cap: Capture | None, d: PlanDecision, bag_labels: dict):
    """(bag the chosen region shows most, fraction) from the label image; a truth planner's own
    bag name; (None, 0) without a camera."""
    if cap is None:
        return None, 0.0
    seg = cap.segmentation
    r = d.region_index
    if seg is not None and cap.label is not None and r is not None and 0 <= r < len(seg.regions):
        return regions_to_bags(seg.region_image, len(seg.regions), cap.label, bag_labels)[r]
    if d.planner in ("scripted", "oracle") and d.bag_name in bag_labels:
        return d.bag_name, 1.0
    return None, 0.0


def _estimate_method(d: PlanDecision) -> str | None:
    """The method of the target estimate the decision used (NboDetails), or None."""
    return d.nbo.estimate_method if d.nbo is not None else None


def _planar_pose_info(p, r) -> dict:
    """The table-plane pose (x, y, theta) of a grasp or a box as JSON-ready data, rounded by r."""
    return {"x": r(p.x), "y": r(p.y), "theta_deg": r(np.degrees(p.theta), 1)}


def decision_info(d: PlanDecision) -> dict:
    """A decision as JSON-ready data (episode.json's "info" of a decision): the core, and the
    fields of every planner's details (their defaults where the planner has none)."""

    def r(v, n=4):
        return None if v is None else round(float(v), n)

    nbo, truth = d.nbo or NboDetails(), d.truth or TruthDetails()
    g, b = d.grasp, nbo.best_bbox
    return {
        "kind": decision_kind(d),
        "planner": d.planner,
        "region": d.region_index,
        "bag": d.bag_name,
        "is_target": d.is_target,
        "reason": d.reason,
        "grasp": None
        if g is None
        else {
            **_planar_pose_info(g, r),
            "width": r(g.width),
            "object_width": r(g.object_width),
            "response": r(g.response, 3),
            "obstacle_response": r(g.obstacle_response, 3),
            "xyz": [r(v) for v in g.X_WG.translation()],
            "z_top": r(g.z_top),
            "z_support": r(g.z_support),
            "pad_contact": r(g.pad_contact),
            "yielding": r(getattr(g, "yielding", 0.0)),
        },
        "push": None if d.push is None else _push_info(d.push, r),
        "best_bbox": None
        if b is None
        else {
            **_planar_pose_info(b, r),
            "object_width": r(b.object_width),
            "response": r(b.response, 3),
            "corners": [[r(v) for v in c] for c in b.corners_W],
        },
        "branch": [int(k) for k in nbo.branch],
        "branches": [
            {"branch": [int(k) for k in br], "first_graspable": ri, "overlap_cm2": r(ov * 1e4, 3)}
            for br, ri, ov in nbo.branches
        ],
        "overlaps_cm2": {str(k): r(v * 1e4, 3) for k, v in nbo.overlaps.items()},
        "tree": [[int(a), None if p is None else int(p)] for a, p in nbo.tree],
        "removals": list(truth.removals),
        "min_removals": truth.min_removals,
        "estimate_method": nbo.estimate_method,
        "plan_ms": round(d.elapsed_ms, 1),
        "target_seen_at": None if d.target_W is None else [r(v) for v in d.target_W],
        "task": None if d.task is None else _task_info(d.task, r),
    }


def decision_kind(d: PlanDecision) -> str:
    """ "pick", "push" or "give_up"."""
    return "pick" if d.ok else "push" if d.is_push else "give_up"


def _xy(v, r) -> list | None:
    return None if v is None else [r(x) for x in v]


def _push_info(p: PushDecision, r) -> dict:
    """decision_info's "push": the push planner's answer (a push, or why none)."""
    return {
        "policy": p.policy,
        "reason": p.reason,
        "region": p.region_index,
        "bag": p.bag_name,
        "start": _xy(p.p_W_start, r),
        "direction": _xy(p.direction, r),
        "distance": r(p.distance),
        "standoff": r(p.standoff),
        "centroid": _xy(p.centroid_W, r),
        "predicted_displacement": _xy(p.displacement, r),
        "shortened": bool(p.shortened),
        "moved": [int(k) for k in p.moved],
        "graspable_before": [int(k) for k in p.graspable_before],
        "graspable": [int(k) for k in p.graspable],
        "free_space": r(p.free_space, 3),
        "considered": int(p.considered),
    }


def _task_info(t: TaskDetails, r) -> dict:
    """decision_info's "task": the task, its threshold, the candidates counted, the grasp."""
    return {
        "task": t.name,
        "suit_threshold": r(t.suit_threshold),
        "candidates": len(t.candidates),
        "valid": sum(c.valid for c in t.candidates),
        "suitable": sum(c.suitable for c in t.candidates),
        "valid_and_suitable": sum(c.valid and c.suitable for c in t.candidates),
        "grasp": None
        if t.grasp is None
        else {
            "m_suit": r(t.grasp.m_suit),
            "suitable": t.grasp.suitable,
            "obstacle_points": t.grasp.n_obstacle_points,
            "xyz": [r(v) for v in t.grasp.X_WG[:3, 3]],
            "approach": [r(v, 3) for v in t.grasp.X_WG[:3, 2]],
        },
    }


def decision_record(
    k: int, t: float, d: PlanDecision, cap: Capture | None, bag_labels: dict, target: str
) -> dict:
    info = decision_info(d)
    bag, frac = _truth_bag(cap, d, bag_labels)
    timing = {"decide_ms": None if cap is None else round(cap.decide_ms, 1)}
    if cap is not None and cap.segmentation is not None:
        timing["segmentation_ms"] = round(float(cap.segmentation.elapsed_ms), 1)
        info["n_regions"] = len(cap.segmentation.regions)
        info["target_region"] = cap.segmentation.target_index
        ev = cap.segmentation.target_evidence  # by color, shape or both (systems/shape_target.py)
        info["target_evidence"] = None if ev is None else asdict(ev)
        info["on_top"] = {
            str(i): [int(v) for v in vs] for i, vs in (cap.segmentation.on_top or {}).items()
        }
    if cap is not None and cap.target_estimate is not None and _estimate_method(d) is not None:
        timing["registration_ms"] = round(float(cap.target_estimate.elapsed_ms), 1)
    if cap is not None:
        info["truth_covering"] = relations.covering(cap.bags, cap.on_top, target)
    return {
        "decision": k,
        "t": round(t, 3),
        "kind": decision_kind(d),
        "what": d.what,
        "is_target": d.is_target,
        "region": d.region_index,
        "bag": d.bag_name,
        "bag_by_label": bag,
        "bag_by_label_fraction": frac,
        "grasp": info["grasp"],
        "branch": info["branch"],
        "overlaps_cm2": info["overlaps_cm2"],
        "reason": d.reason,
        "timing_ms": timing,
        "info": info,
    }


def push_outcome(
    a, decision: PlanDecision, name: str | None, before: Capture | None, after: Capture | None
) -> dict:
    """An action record's "push": what was planned and predicted, the gripper's measured travel,
    the displacement seen in the next image (`after`'s segmentation; systems/push_planning.py
    measured_displacement) and, from the simulator's truth, that of `name`, the bag the pushed
    region shows most (its label)."""
    p, st = decision.push, a.status
    assert p is not None

    def r(v):
        return round(float(v), 4)

    seen = None
    if after is not None and after.segmentation is not None:
        seen = measured_displacement(p, after.segmentation, TableGrid())
    true = None
    if (
        name
        and before is not None
        and after is not None
        and name in after.bags
        and name in before.bags
    ):
        true = (after.bags[name].p_WO - before.bags[name].p_WO)[:2]
    return {
        "start": [r(v) for v in a.request.p_W_start],
        "direction": [r(v) for v in a.request.direction],
        "distance": r(a.request.distance),
        "travel": None if math.isnan(st.travel) else r(st.travel),
        "max_lag": r(st.max_lag),
        "predicted_displacement": _xy(p.displacement, r),
        "measured_displacement": _xy(seen, r),
        "true_displacement": _xy(true, r),
    }


def action_record(k: int, a, decision: dict, push: dict | None = None) -> dict:
    st, req = a.status, a.request
    if a.is_push:
        return {
            "action": k if a.moved else None,
            "decision": a.decision,
            "kind": "push",
            "what": req.what,
            "bag_by_label": decision["bag_by_label"],
            "is_target": False,
            "reason": decision["reason"],
            "outcome": st.outcome,
            "detail": st.detail,
            "t_start": round(st.t_start, 3),
            "t_end": round(st.t_end, 3),
            "phases": {m: round(v, 3) for m, v in st.phases.items()},
            "push": push,
        }
    grasp = decision["grasp"] or {}
    return {
        "kind": "pick",
        "yielding": grasp.get("yielding", 0.0),
        "action": k if a.moved else None,
        "decision": a.decision,
        "what": req.what,
        "bag_by_label": decision["bag_by_label"],
        "is_target": decision["is_target"],
        "reason": decision["reason"],
        "grasp": pose_record(req.X_WG),
        "width": round(float(req.width), 4),
        "place": [round(float(v), 4) for v in req.place],
        "outcome": st.outcome,
        "detail": st.detail,
        "closed_width": None if math.isnan(st.closed_width) else round(st.closed_width, 4),
        "t_start": round(st.t_start, 3),
        "t_end": round(st.t_end, 3),
        "phases": {m: round(v, 3) for m, v in st.phases.items()},
    }


def episode_result(
    scenario,
    state,
    recorder: EpisodeRecorder,
    final_bags: dict,
    bag_labels: dict,
    sim_time: float,
    reason: str,
    trial=None,
) -> dict:
    """The episode.json dict (without wall time and figures)."""
    decisions = [
        decision_record(k, e.t, e.decision, recorder.capture_at(e.t), bag_labels, scenario.target)
        for k, e in enumerate(state.decisions, start=1)
    ]
    records, n = [], 0
    for a in state.actions:
        n += a.moved
        push = None
        if a.is_push:
            after = state.decisions[a.decision] if a.decision < len(state.decisions) else None
            push = push_outcome(
                a,
                state.decisions[a.decision - 1].decision,
                decisions[a.decision - 1]["bag_by_label"],
                recorder.capture_at(state.decisions[a.decision - 1].t),
                recorder.capture_at(after.t) if after is not None else None,
            )
        records.append(action_record(n, a, decisions[a.decision - 1], push))
    removed = [
        r["bag_by_label"] or r["what"]
        for r in records
        if r["outcome"] == "done" and not r["is_target"]
    ]
    target = final_bags[scenario.target]
    return {
        "scenario": scenario.name,
        "planner": scenario.planner.name,
        "seed": int(scenario.seed),
        "trial": trial,
        # The supervisor's verdict: it saw the target resting at its place (truth.monitor's
        # target_check, the same relations), at the instant the simulation stopped.
        "success": state.mode == EpisodeMode.DONE,
        "actions": int(state.n_actions),
        # Pushes among the actions, and picks whose fingers pressed into a neighbour.
        "pushes": int(state.n_pushes),
        "yielding_grasps": sum(
            r["kind"] == "pick" and r["action"] is not None and (r["yielding"] or 0) > 0
            for r in records
        ),
        "removed": removed,
        "target": scenario.target,
        "sim_time_s": round(sim_time, 3),
        "wall_time_s": None,
        "reason": reason,
        "remove_order": list(scenario.planner.remove) or None,
        # The target went off with another bag: the simulator finds it in the drop bin, or the
        # camera saw it there.
        "target_carried_off": bool(
            relations.in_drop_bin(target, scenario.drop) or state.target_carried_off
        ),
        "target_carried_off_seen": bool(state.target_carried_off),
        "removed_in_drop_bin": {
            n: relations.in_drop_bin(final_bags[n], scenario.drop)
            for n in removed
            if n in final_bags
        },
        "final_positions": {n: [round(float(v), 4) for v in b.p_WO] for n, b in final_bags.items()},
        "decisions": decisions,
        "records": records,
        "figures": [],
        "config": scenario_to_dict(scenario),
    }


def derived_config(seg, planner) -> dict:
    """episode.json's "derived_config": what the systems ran with beyond `config`, the values
    the episode derives from the pile. seg: the diagrams.perception_config.SegmenterSetup
    (its config: the palette and the largest bag; the target's color); planner: the
    PlannerConfig (Scenario.planner_config: how deep the pads may reach, the seed of what it
    draws at random)."""
    cfg = seg.config
    return {
        "perception": {
            "colors": [c.name for c in cfg.colors],
            "target_color": seg.target_color,
            "bag_max_size": [round(float(v), 4) for v in cfg.bag_max_size],
            "bag_max_thickness": round(float(cfg.bag_max_thickness), 4),
            "footprint_bag_size": [round(float(v), 4) for v in cfg.footprint_bag_size],
        },
        "planner": {
            "grasp": {"max_pad_depth": round(float(planner.grasp.max_pad_depth), 4)},
            "seed": planner.seed,
        },
    }


# ---------------------------------------------------------------------------------------------
# Step figures


def _box_W(grasp) -> np.ndarray | None:
    if grasp is None:
        return None
    c = np.asarray(grasp.corners_W, float)
    return np.column_stack([c, np.full(len(c), float(grasp.z_top))])


def snapshot(cap: Capture, intrinsics: tuple, bag_labels: dict) -> DecisionSnapshot:
    """The step figure's content of one capture."""
    d, seg = cap.decision, cap.segmentation
    snap = DecisionSnapshot(
        t=cap.t,
        rgb=cap.rgb,
        X_WC=cap.X_WC,
        intrinsics=intrinsics,
        title=f"{decision_kind(d)} {d.what}: {d.reason}",
        best_bbox_W=_box_W(d.nbo and d.nbo.best_bbox),
        grasp_box_W=_box_W(d.grasp),
    )
    r = d.region_index
    if seg is not None:
        snap.region_image = seg.region_image
        snap.region_names = [f"{k}:{reg.color_name or '?'}" for k, reg in enumerate(seg.regions)]
        snap.target_index = seg.target_index
        snap.unexplained_W = np.asarray(seg.unexplained, float).reshape(-1, 3)
        te = cap.target_estimate
        if te is not None:
            pts = te.outline if len(te.outline) else te.points
            snap.target_estimate_W = np.asarray(pts, float).reshape(-1, 3)
            snap.estimate_as_points = te.X_WO is not None
        task = d.task or TaskDetails()
        if task.candidates:
            snap.task_points_W = np.array([c.p_W for c in task.candidates], float)
            snap.task_suitable = np.array([c.suitable and c.valid for c in task.candidates])
        if task.grasp is not None:
            snap.task_star = (np.asarray(task.grasp.p_W, float), task.grasp.X_WG[:3, 2])
        pairs = [(p, a) for a, p in (d.nbo.tree if d.nbo else []) if p is not None]
        if not pairs:
            focus = {k for k in (seg.target_index, r) if k is not None}
            pairs = [ik for ik in (seg.compared_points or {}) if ik[0] in focus]
        pts = [
            np.asarray(q, float).reshape(-1, 3)
            for ik in pairs
            for q in (seg.compared_points or {}).get(ik, ())
        ]
        if pts:
            snap.compared_W = np.concatenate(pts)
        if r is not None and 0 <= r < len(seg.regions):
            snap.selected_mask = seg.regions[r].mask
    elif cap.label is not None and d.bag_name in bag_labels:
        snap.selected_mask = cap.label == int(bag_labels[d.bag_name])
    return snap


def write_figures(
    result: dict, recorder: EpisodeRecorder, intrinsics: tuple, bag_labels: dict, out_dir
) -> list:
    """decision_<k>.png for every decision the camera saw; returns the file names."""
    snaps = []
    for rec in result["decisions"]:
        cap = recorder.capture_at(rec["t"]) if rec["t"] is not None else None
        snaps.append(
            None if cap is None or cap.rgb is None else snapshot(cap, intrinsics, bag_labels)
        )
    m = 0.08  # the pile area and a margin: the same view in every step figure
    area = ((PILE_X[0] - m, PILE_X[1] + m), (PILE_Y[0] - m, PILE_Y[1] + m))
    return [Path(f).name for f in draw_steps(snaps, result["decisions"], out_dir, area)]
