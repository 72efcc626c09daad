"""The judge of task-grasp success (truth/task_grasp.py) on hand-built poses and contacts: a
target box held between two pad boxes (a tiny continuous plant computes their point contacts,
nothing is simulated), its pose and the contacts fixed into TaskGraspJudge, its samples counted."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, ProximityProperties
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, ContactModel, CoulombFriction
from pydrake.multibody.tree import SpatialInertia, UnitInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from pile_retrieval.models.household import PartBox
from pile_retrieval.truth.task_grasp import (
    LIFTED,
    PART_TOLERANCE,
    SAMPLE_PERIOD,
    TaskGraspJudge,
    TaskGraspRecord,
    in_part,
    pad_contacts,
)

HALF = 0.03  # the target: a 6 cm cube, O at its centre
PAD = (0.01, 0.02, 0.02)  # a pad's size, m: 1 cm thick along y
CORNERS_O = np.array(
    [[x, y, z] for x in (-HALF, HALF) for y in (-HALF, HALF) for z in (-HALF, HALF)]
)


def test_in_part_grows_the_box_by_the_tolerance():
    part = PartBox(center=[0.05, 0.0, 0.02], size=[0.02, 0.04, 0.01])
    assert in_part([0.05, 0.0, 0.02], part)
    assert in_part([0.06 + PART_TOLERANCE - 1e-6, 0.02, 0.025], part)  # a corner, grown
    assert not in_part([0.06 + PART_TOLERANCE + 1e-6, 0.0, 0.02], part)
    assert not in_part([0.05, 0.0, 0.025 + PART_TOLERANCE + 1e-6], part)
    assert in_part([0.065, 0.0, 0.02], part, tolerance=0.005)
    assert not in_part([0.065, 0.0, 0.02], part, tolerance=0.0)


def test_a_record_succeeds_when_every_carried_sample_was_inside():
    assert not TaskGraspRecord().success  # never carried
    assert TaskGraspRecord(carried=3, inside=3).success
    assert not TaskGraspRecord(carried=3, inside=2).success


class Held:
    """A plant of the target and two pads, posed by hand; its contact results and body poses."""

    def __init__(self):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
        plant.set_contact_model(ContactModel.kPoint)
        props = ProximityProperties()
        props.AddProperty("material", "coulomb_friction", CoulombFriction(0.5, 0.5))
        inertia = SpatialInertia(0.1, np.zeros(3), UnitInertia.SolidBox(*PAD))
        self.bodies, self.geometries = {}, {}
        for name, size in (("target", (2 * HALF,) * 3), ("left", PAD), ("right", PAD)):
            body = plant.AddRigidBody(name, inertia)
            self.bodies[name] = body
            self.geometries[name] = plant.RegisterCollisionGeometry(
                body, RigidTransform(), Box(*size), name, props
            )
        plant.Finalize()
        self.plant = plant
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()

    def pose(self, p_WO, pads=("left", "right"), pad_offset_O=(0.0, 0.0)):
        """The target's O at p_WO (unrotated); the named pads pressed 1 mm into its -y / +y
        faces, their centres at (x, z) = pad_offset_O in O. Returns (contacts, body poses)."""
        ctx = self.plant.GetMyMutableContextFromRoot(self.context)
        p_WO = np.asarray(p_WO, float)
        self.plant.SetFreeBodyPose(ctx, self.bodies["target"], RigidTransform(p_WO))
        dx, dz = pad_offset_O
        for name, side in (("left", -1.0), ("right", 1.0)):
            y = side * (HALF + 0.5 * PAD[1] - 0.001) if name in pads else side * 0.5
            self.plant.SetFreeBodyPose(ctx, self.bodies[name], RigidTransform(p_WO + [dx, y, dz]))
        contacts = self.plant.get_contact_results_output_port().Eval(ctx)
        poses = self.plant.get_body_poses_output_port().Eval(ctx)
        return contacts, poses

    def judge(self, part):
        return TaskGraspJudge(
            part,
            int(self.bodies["target"].index()),
            CORNERS_O,
            {self.geometries["left"]: "left", self.geometries["right"]: "right"},
            {self.geometries["target"]},
        )


@pytest.fixture(scope="module")
def held():
    return Held()


def test_pad_contacts_are_the_pads_against_the_target(held):
    contacts, _ = held.pose([0.5, 0.0, 0.2], pad_offset_O=(0.01, -0.005))
    found = pad_contacts(
        contacts, {held.geometries["left"], held.geometries["right"]}, {held.geometries["target"]}
    )
    assert sorted(g for g, _ in found) == sorted(
        [held.geometries["left"], held.geometries["right"]]
    )
    for g, p_W in found:  # on the target's face, within the 1 mm overlap
        side = -1.0 if g == held.geometries["left"] else 1.0
        assert p_W[1] == pytest.approx(side * HALF, abs=0.001)
    mean = np.mean([p for _, p in found], axis=0)
    # Box on box: the contact point lies in the overlap of the pad with the face.
    assert abs(mean[0] - 0.51) <= 0.5 * PAD[0] + 1e-9
    assert abs(mean[2] - 0.195) <= 0.5 * PAD[2] + 1e-9
    assert pad_contacts(contacts, {held.geometries["left"]}, set()) == []


def run_judge(held, part, contacts, poses, samples=3):
    judge = held.judge(part)
    ctx = judge.CreateDefaultContext()
    judge.GetInputPort("contact_results").FixValue(ctx, AbstractValue.Make(contacts))
    judge.GetInputPort("body_poses").FixValue(ctx, AbstractValue.Make(poses))
    sim = Simulator(judge, ctx)
    sim.AdvanceTo((samples - 0.5) * SAMPLE_PERIOD)  # samples at 0, SAMPLE_PERIOD, ...
    return judge.GetOutputPort("task_grasp").Eval(ctx)


def test_a_target_carried_by_its_part_succeeds(held):
    contacts, poses = held.pose([0.5, 0.0, 0.2], pad_offset_O=(0.012, 0.0))
    part = PartBox(center=[0.012, 0.0, 0.0], size=[0.01, 0.06, 0.02])
    rec = run_judge(held, part, contacts, poses)
    assert (rec.carried, rec.inside, rec.success) == (3, 3, True)
    assert len(rec.points_O) == 3
    p = np.array(rec.points_O[0])
    assert abs(p[0] - 0.012) <= 0.5 * PAD[0] + 1e-4 and abs(p[1]) < 1e-3
    assert abs(p[2]) <= 0.5 * PAD[2] + 1e-4


def test_a_target_carried_by_another_part_fails(held):
    contacts, poses = held.pose([0.5, 0.0, 0.2], pad_offset_O=(-0.015, 0.0))
    part = PartBox(center=[0.02, 0.0, 0.0], size=[0.01, 0.06, 0.06])  # 2 cm off the pads
    rec = run_judge(held, part, contacts, poses)
    assert (rec.carried, rec.inside, rec.success) == (3, 0, False)


def test_a_target_held_on_the_table_is_not_carried(held):
    # Its lowest point just under LIFTED: held, not yet carried.
    contacts, poses = held.pose([0.5, 0.0, HALF + 0.5 * LIFTED])
    rec = run_judge(held, PartBox(center=[0.0, 0.0, 0.0], size=[0.06, 0.06, 0.06]), contacts, poses)
    assert (rec.carried, rec.success, rec.points_O) == (0, False, [])


def test_a_target_touched_by_one_pad_is_not_carried(held):
    contacts, poses = held.pose([0.5, 0.0, 0.2], pads=("left",))
    rec = run_judge(held, PartBox(center=[0.0, 0.0, 0.0], size=[0.06, 0.06, 0.06]), contacts, poses)
    assert (rec.carried, rec.success) == (0, False)
