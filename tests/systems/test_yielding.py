"""Yielding grasps (Scene.yielding): known answers on hand-built scenes of flat rectangular
boxes on the table, their long sides along W's y.

The row (top view, x to the right): three boxes 0.08 m wide and 0.14 m long, flush side by side,
M 5 cm high, L and R 3 cm:

    L  x in [0.52, 0.60]   M  x in [0.60, 0.68]   R  x in [0.68, 0.76]   |y| <= 0.07

M has no ordinary grasp: across it a finger lands on L or R, along it the box is longer than
the jaws open. Pressing yield_depth into L and R, the fingers get down beside M's edges, below
its mid-height. In a row of equal boxes they would not: no yielding grasp there.

The physical row (FLUSH_ROW, slow): three lumped bags 14 x 8 cm flush along y_W, the middle one
4.5 cm thick, its neighbours 2.5 cm, the middle one picked by PickAndPlace with its yielding
grasp planned on the true bags' tops.
"""

import math

import numpy as np
import pytest
from helpers import region

from pile_retrieval.models.robot import GRIPPER
from pile_retrieval.systems.checks import ConfigError
from pile_retrieval.systems.geometry2d import rectangle_points
from pile_retrieval.systems.grasp_filters import GraspConfig, GraspFilterBank
from pile_retrieval.systems.scene import Scene, regions_above
from pile_retrieval.systems.segmentation_types import Segmentation
from pile_retrieval.systems.table_grid import TableGrid

GRID = TableGrid()
CFG = GraspConfig()
TOP = 0.03
TOP_M = 0.05
IL, IM, IR, ION = 0, 1, 2, 3
ROW = [(0.52, 0.60), (0.60, 0.68), (0.68, 0.76)]


def bank_of(**kw) -> GraspFilterBank:
    return GraspFilterBank(GRID, GraspConfig(**kw), GRIPPER)


@pytest.fixture(scope="module")
def bank():
    return bank_of()


def box_pts(x0, x1, y0, y1, z):
    return rectangle_points((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0, 0.0, z)


def row_scene(bank, on_middle: bool = False, top_m: float = TOP_M) -> Scene:
    """The row L, M (top_m high), R; with `on_middle`, a fourth box 0.05 x 0.10 m lying on M
    (top 3 cm above M's)."""
    boxes = [(x0, x1, -0.07, 0.07, top_m if k == IM else TOP) for k, (x0, x1) in enumerate(ROW)]
    on_top = {k: [] for k in range(4 if on_middle else 3)}
    if on_middle:
        boxes.append((0.615, 0.665, -0.05, 0.05, top_m + TOP))
        on_top[IM] = [ION]
    regs = [region(k, box_pts(*b)) for k, b in enumerate(boxes)]
    return Scene.from_segmentation(Segmentation(regions=regs, target_index=IM, on_top=on_top), bank)


def tip_z(g) -> float:
    return float(g.X_WG.translation()[2]) - GRIPPER.tip_offset


def test_the_middle_of_a_flush_row_is_grasped_pressing_into_its_neighbours(bank):
    scene = row_scene(bank)
    assert scene.graspable(IM) is None
    g = scene.yielding(IM)
    assert g is not None
    assert abs(math.cos(g.theta)) > 0.999  # closing along x: across the row
    assert abs(g.x - 0.64) < 0.005 and abs(g.y) < 0.005
    assert 0.0 < g.yielding <= CFG.yield_depth + 1e-6
    # The tips stop yield_depth below the neighbours' tops (float32 height images).
    assert tip_z(g) == pytest.approx(TOP - CFG.yield_depth, abs=1e-6)
    assert g.yielding == pytest.approx(CFG.yield_depth, abs=1e-6)
    assert g.pad_contact >= CFG.min_pad_contact
    assert g.z_support == 0.0 and g.z_top == pytest.approx(TOP_M)
    assert g.obstacle_response == 1.0
    # The same answer again, from the memo.
    assert scene.yielding(IM) is g


def test_the_tips_never_go_below_the_clearance_over_the_table():
    g = row_scene(bank_of(yield_depth=0.03)).yielding(IM)
    assert g is not None
    assert tip_z(g) == pytest.approx(CFG.tip_clearance, abs=1e-6)
    assert g.yielding == pytest.approx(TOP - CFG.tip_clearance, abs=1e-6)


def test_a_row_of_equal_boxes_has_no_yielding_grasp(bank):
    # The tips would stop yield_depth below the neighbours' tops: above M's mid-height, where
    # the pads pinch a bag's rounded shoulder and it slips out (the physical test below).
    scene = row_scene(bank, top_m=TOP)
    assert TOP - CFG.yield_depth > TOP / 2
    assert scene.graspable(IM) is None and scene.yielding(IM) is None


def test_without_yield_depth_there_is_no_yielding_grasp():
    assert row_scene(bank_of(yield_depth=0.0)).yielding(IM) is None


def test_what_lies_on_the_middle_box_still_blocks_it(bank):
    scene = row_scene(bank, on_middle=True)
    assert regions_above(scene, [IM]) == {IM, ION} and regions_above(scene, [IL]) == {IL}
    assert scene.graspable(IM) is None and scene.yielding(IM) is None
    # With the box on it gone the yielding grasp is back.
    g = scene.yielding(IM, removed=frozenset({ION}))
    assert g is not None and tip_z(g) == pytest.approx(TOP - CFG.yield_depth, abs=1e-6)


def test_a_graspable_region_has_no_yielding_grasp(bank):
    # L alone on the table: an ordinary grasp does.
    regs = [region(0, box_pts(0.52, 0.60, -0.07, 0.07, TOP))]
    scene = Scene.from_segmentation(Segmentation(regions=regs, on_top={0: []}), bank)
    assert scene.graspable(0) is not None and scene.yielding(0) is None


@pytest.mark.parametrize("bad", [-0.001, 0.031, float("nan")])
def test_yield_depth_is_checked(bad):
    with pytest.raises(ConfigError, match="field 'yield_depth'"):
        bank_of(yield_depth=bad)


# The physical row: three lumped bags 14 x 8 cm along x_W, flush side by side along y_W, the
# red one (4.5 cm thick) in the middle of two 2.5 cm thick.
FLUSH_ROW = """
name: flush_row
target: red
bags:
  - {name: left, color: [0.1, 0.1, 0.8],
     size: [0.14, 0.08, 0.025], mass: 0.10, xyz: [0.6, -0.08, 0.0135], rpy_deg: [0, 0, 0]}
  - {name: red, color: [0.8, 0.1, 0.1],
     size: [0.14, 0.08, 0.045], mass: 0.15, xyz: [0.6, 0.0, 0.0235], rpy_deg: [0, 0, 0]}
  - {name: right, color: [0.1, 0.8, 0.1],
     size: [0.14, 0.08, 0.025], mass: 0.10, xyz: [0.6, 0.08, 0.0135], rpy_deg: [0, 0, 0]}
planner: {name: scripted}
station: {render: false}
"""
ROW_NAMES = ["left", "red", "right"]
PLACE = np.array([0.30, -0.45, 0.05])


def _pick_diagram():
    """The station of FLUSH_ROW with PickAndPlace driving its arm and gripper; the request is
    the diagram's input port "request"."""
    from pydrake.all import AbstractValue, DiagramBuilder, Simulator

    from pile_retrieval.diagrams.scenario_loader import load_scenario_text
    from pile_retrieval.diagrams.station import MakeStation
    from pile_retrieval.models import robot
    from pile_retrieval.systems.pick_and_place import PickAndPlace
    from pile_retrieval.systems.pick_interface import PickRequest
    from pile_retrieval.systems.pick_motion import iiwa_gripper_kinematics

    h = MakeStation(load_scenario_text(FLUSH_ROW, "flush_row.yaml"))
    builder = DiagramBuilder()
    station = builder.AddSystem(h.diagram)
    kin = iiwa_gripper_kinematics(h.controller_plant)
    pnp = builder.AddSystem(PickAndPlace(kin, robot.IIWA_HOME_Q, h.config.gripper))
    for port in ("iiwa.position_measured", "gripper.state_measured"):
        builder.Connect(station.GetOutputPort(port), pnp.GetInputPort(port))
    for port in ("iiwa.position", "gripper.position"):
        builder.Connect(pnp.GetOutputPort(port), station.GetInputPort(port))
    builder.ExportInput(pnp.GetInputPort("request"), "request")
    diagram = builder.Build()
    sim = Simulator(diagram)
    request = diagram.GetInputPort("request").FixValue(
        sim.get_mutable_context(), AbstractValue.Make(PickRequest())
    )
    sim.Initialize()
    return h, station, pnp, sim, request, kin


def _states(h, station, sim) -> dict:
    from pile_retrieval.truth.bag_state import station_bag_states

    return station_bag_states(h, station.GetMyContextFromRoot(sim.get_context()))


def pick_the_middle_of_a_flush_row(bank) -> dict:
    """Settles FLUSH_ROW, plans the red bag's yielding grasp on a top-down Scene of the true
    bags, picks it with PickAndPlace. Returns the figures: the grasp, the outcome, the red
    bag's highest bottom while held, each neighbour's largest top rise and xy move."""
    from pile_retrieval.models import robot
    from pile_retrieval.systems.pick_interface import PickRequest

    h, station, pnp, sim, request, kin = _pick_diagram()
    sim.AdvanceTo(1.0)  # the bags settle
    start = _states(h, station, sim)
    regs = [region(k, start[n].top_points(), n) for k, n in enumerate(ROW_NAMES)]
    seg = Segmentation(regions=regs, target_index=1, on_top={k: [] for k in range(3)})
    scene = Scene.from_segmentation(seg, bank)
    g = scene.yielding(1)
    out = {"graspable": scene.graspable(1), "grasp": g}
    if g is None:
        return out
    X_GW = g.X_WG.inverse()
    request.GetMutableData().set_value(
        PickRequest(
            id=1,
            X_WG=g.X_WG,
            width=g.width,
            place=PLACE,
            p_GO=X_GW.multiply(start["red"].p_WO),
            what="red",
        )
    )
    held, rise, st, tip = 0.0, {n: 0.0 for n in ("left", "right")}, None, np.inf
    for _ in range(600):
        sim.AdvanceTo(sim.get_context().get_time() + 0.05)
        st = pnp.GetOutputPort("status").Eval(pnp.GetMyContextFromRoot(sim.get_context()))
        now = _states(h, station, sim)
        if st.mode == "CLOSE":
            q = station.GetOutputPort("iiwa.position_measured").Eval(
                station.GetMyContextFromRoot(sim.get_context())
            )
            tip = min(tip, kin.fk(q).translation()[2] - robot.GRIPPER.tip_offset)
        if st.mode in ("LIFT", "CARRY"):
            held = max(held, now["red"].bottom_z)
        for n in rise:
            rise[n] = max(rise[n], now[n].top_z - start[n].top_z)
        if st.finished:
            break
    sim.AdvanceTo(sim.get_context().get_time() + 0.5)  # settle
    end = _states(h, station, sim)
    out.update(
        status=st,
        held_bottom=held,
        tip_z=float(tip),
        rise=rise,
        moved={n: float(np.linalg.norm(end[n].p_WO[:2] - start[n].p_WO[:2])) for n in rise},
        red_to_place=float(np.linalg.norm(end["red"].p_WO[:2] - PLACE[:2])),
    )
    return out


@pytest.fixture(scope="module")
def flush_row_pick(bank) -> dict:
    return pick_the_middle_of_a_flush_row(bank)


@pytest.mark.slow
def test_the_yielding_pick_of_a_flush_row_leaves_the_neighbours_on_the_table(flush_row_pick):
    f = flush_row_pick
    assert f["graspable"] is None and f["grasp"] is not None
    assert abs(math.sin(f["grasp"].theta)) > 0.999  # closing along y: across the row
    assert f["grasp"].yielding > 0
    for n in ("left", "right"):
        assert f["rise"][n] < 0.01 and f["moved"][n] < 0.03, (n, f["rise"], f["moved"])


@pytest.mark.slow
def test_the_middle_bag_of_a_flush_row_is_lifted_by_its_yielding_grasp(flush_row_pick):
    f = flush_row_pick
    st = f["status"]
    assert st.outcome == "done", (st.outcome, st.detail, st.phases)
    assert f["held_bottom"] > 0.05  # lifted clear of the table
