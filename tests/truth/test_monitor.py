"""PileMonitor on fixed inputs: body poses and velocities (lumped bags) or vertex positions (FEM
bags) fixed into its ports, its "bags" and "target_check" outputs evaluated against known
answers."""

import math

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import GeometryConfigurationVector, GeometryId
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialVelocity
from pydrake.systems.analysis import Simulator

from pile_retrieval.models.bags import box_tet_mesh
from pile_retrieval.truth import relations
from pile_retrieval.truth.bag_state import BagLayout
from pile_retrieval.truth.monitor import SPEED_PERIOD, PileMonitor

PLACE = [0.30, -0.45, 0.0]
SIZE = [0.15, 0.09, 0.04]


def cell_poses(x, y, z=0.02) -> list:
    """Body 0 (the world) and a three-cell bag along W's x, centred at (x, y, z)."""
    return [RigidTransform()] + [RigidTransform([x + d, y, z]) for d in (-0.05, 0.0, 0.05)]


def still(n=4) -> list:
    return [SpatialVelocity(np.zeros(3), np.zeros(3)) for _ in range(n)]


def lumped_monitor(poses, velocities):
    monitor = PileMonitor([BagLayout("red", SIZE, [1, 2, 3])], {}, "red", PLACE)
    ctx = monitor.CreateDefaultContext()
    monitor.GetInputPort("body_poses").FixValue(ctx, AbstractValue.Make(poses))
    monitor.GetInputPort("body_spatial_velocities").FixValue(ctx, AbstractValue.Make(velocities))
    return monitor, ctx


def check(monitor, ctx):
    c = monitor.GetOutputPort("target_check").Eval(ctx)
    return c.at_place, c.at_rest


def test_ports_are_named():
    monitor, _ = lumped_monitor(cell_poses(*PLACE[:2]), still())
    assert [monitor.get_input_port(i).get_name() for i in range(monitor.num_input_ports())] == [
        "body_poses",
        "body_spatial_velocities",
        "deformable_positions",
        "query_object",
    ]
    assert [monitor.get_output_port(i).get_name() for i in range(monitor.num_output_ports())] == [
        "bags",
        "on_top",
        "target_check",
    ]


def test_a_still_target_at_its_place_is_at_place_and_at_rest():
    monitor, ctx = lumped_monitor(cell_poses(*PLACE[:2]), still())
    bag = monitor.GetOutputPort("bags").Eval(ctx)["red"]
    np.testing.assert_allclose(bag.p_WO, [PLACE[0], PLACE[1], 0.02], atol=1e-12)
    assert bag.speed == 0.0 and bag.bottom_z == pytest.approx(0.0)
    assert check(monitor, ctx) == (True, True)


def test_a_moving_target_at_its_place_is_not_at_rest():
    v = still()
    v[3] = SpatialVelocity(np.zeros(3), [0.0, 0.03, -0.04])  # one cell slides and sinks
    monitor, ctx = lumped_monitor(cell_poses(*PLACE[:2]), v)
    assert monitor.GetOutputPort("bags").Eval(ctx)["red"].speed == pytest.approx(0.05)
    assert check(monitor, ctx) == (True, False)


def test_a_target_slower_than_the_rest_speed_is_at_rest():
    v = still()
    v[1] = SpatialVelocity(np.zeros(3), [0.5 * relations.REST_SPEED, 0.0, 0.0])
    monitor, ctx = lumped_monitor(cell_poses(*PLACE[:2]), v)
    assert check(monitor, ctx) == (True, True)


def test_a_target_in_free_fall_above_its_place_is_neither():
    # 10 cm up (its lowest point too high to rest on the table), falling at 1 m/s.
    v = [SpatialVelocity(np.zeros(3), [0.0, 0.0, -1.0]) for _ in range(4)]
    monitor, ctx = lumped_monitor(cell_poses(PLACE[0], PLACE[1], 0.10), v)
    assert monitor.GetOutputPort("bags").Eval(ctx)["red"].speed == pytest.approx(1.0)
    assert check(monitor, ctx) == (False, False)


def test_a_still_target_away_from_its_place_is_at_rest_only():
    monitor, ctx = lumped_monitor(cell_poses(PLACE[0] + 0.1, PLACE[1]), still())
    assert check(monitor, ctx) == (False, True)


def test_the_check_follows_new_input_values():
    monitor, ctx = lumped_monitor(cell_poses(*PLACE[:2]), still())
    assert check(monitor, ctx) == (True, True)
    v = still()
    v[2] = SpatialVelocity([0.0, 0.0, 2.0], np.zeros(3))  # a spin alone does not move a centre
    monitor.GetInputPort("body_spatial_velocities").FixValue(ctx, AbstractValue.Make(v))
    assert check(monitor, ctx) == (True, True)
    v[2] = SpatialVelocity(np.zeros(3), [0.2, 0.0, 0.0])
    monitor.GetInputPort("body_spatial_velocities").FixValue(ctx, AbstractValue.Make(v))
    assert check(monitor, ctx) == (True, False)


def fem_monitor(vertices):
    gid = GeometryId.get_new_id()
    ref, _ = box_tet_mesh(SIZE, (3, 2, 1))
    ref = ref + [PLACE[0], PLACE[1], 0.5 * SIZE[2]]
    monitor = PileMonitor([BagLayout("red", SIZE, [], gid, ref)], {}, "red", PLACE)
    ctx = monitor.CreateDefaultContext()
    monitor.GetInputPort("body_poses").FixValue(ctx, AbstractValue.Make([RigidTransform()]))

    def fix(v):
        q = GeometryConfigurationVector()
        q.set_value(gid, np.asarray(v, float).ravel())
        monitor.GetInputPort("deformable_positions").FixValue(ctx, AbstractValue.Make(q))

    fix(ref if vertices is None else vertices)
    return monitor, ctx, ref, fix


def test_an_fem_target_is_not_at_rest_before_its_speed_is_known():
    monitor, ctx, ref, _ = fem_monitor(None)
    bag = monitor.GetOutputPort("bags").Eval(ctx)["red"]
    assert math.isnan(bag.speed)
    np.testing.assert_allclose(bag.p_WO, [PLACE[0], PLACE[1], 0.02], atol=1e-12)
    assert check(monitor, ctx) == (True, False)


def test_an_fem_targets_speed_is_its_fastest_vertex_between_samples():
    monitor, ctx, ref, fix = fem_monitor(None)
    sim = Simulator(monitor, ctx)
    sim.Initialize()
    sim.AdvanceTo(1.5 * SPEED_PERIOD)  # samples at 0 and SPEED_PERIOD: nothing moved
    assert monitor.GetOutputPort("bags").Eval(ctx)["red"].speed == pytest.approx(0.0)
    assert check(monitor, ctx) == (True, True)
    moved = ref.copy()
    moved[0] += [0.0, 0.0, 0.003]  # one vertex 3 mm up in one period: 0.06 m/s
    fix(moved)
    sim.AdvanceTo(2.5 * SPEED_PERIOD)
    speed = monitor.GetOutputPort("bags").Eval(ctx)["red"].speed
    assert speed == pytest.approx(0.003 / SPEED_PERIOD)
    assert check(monitor, ctx) == (True, False)
    sim.AdvanceTo(3.5 * SPEED_PERIOD)  # still again since the last sample
    fix(moved)  # the outputs depend on the inputs, which the plant sets at every step
    assert monitor.GetOutputPort("bags").Eval(ctx)["red"].speed == pytest.approx(0.0)
    assert check(monitor, ctx) == (True, True)
