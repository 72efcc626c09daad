"""Bag generators: tet meshes, lumped cell chains, their masses, labels and start poses."""

import numpy as np
import pytest
from pydrake.geometry import RenderLabel
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.systems.framework import DiagramBuilder

from pile_retrieval.diagrams.scenario import BagSpec
from pile_retrieval.models.bags import (
    FemBagParams,
    LumpedBagParams,
    add_fem_bag,
    add_lumped_bag,
    bag_pose,
    box_tet_mesh,
    fem_mesh_file,
    lumped_bag_pose,
    sphere_grid,
    tet_volumes,
)

SPEC = BagSpec(
    name="red",
    color=[0.8, 0.1, 0.1],
    size=[0.14, 0.085, 0.04],
    mass=0.12,
    xyz=[0.6, 0.05, 0.03],
    rpy_deg=[0, 0, 30],
)


def _plant(time_step=0.002, approximation="lagged"):
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=time_step, discrete_contact_approximation=approximation),
        builder,
    )
    return builder, plant, scene_graph


@pytest.mark.parametrize("divisions", [(1, 1, 1), (4, 3, 1), (3, 2, 2)])
def test_box_tet_mesh_fills_the_box_with_positive_tets(divisions):
    size = (0.14, 0.085, 0.04)
    verts, tets = box_tet_mesh(size, divisions)
    nx, ny, nz = divisions
    assert verts.shape == ((nx + 1) * (ny + 1) * (nz + 1), 3)
    assert tets.shape == (6 * nx * ny * nz, 4)
    vol = tet_volumes(verts, tets)
    assert np.all(vol > 0)
    assert vol.sum() == pytest.approx(np.prod(size), rel=1e-9)
    np.testing.assert_allclose(verts.min(axis=0), -np.array(size) / 2)
    np.testing.assert_allclose(verts.max(axis=0), np.array(size) / 2)
    # Conforming: every interior face is shared by exactly two tetrahedra, boundary faces by one,
    # and the boundary has the area of the box surface.
    faces = {}
    for t in tets:
        for f in ((0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)):
            key = tuple(sorted(t[list(f)]))
            faces[key] = faces.get(key, 0) + 1
    assert set(faces.values()) <= {1, 2}
    area = 0.0
    for key, count in faces.items():
        if count == 1:
            a, b, c = verts[list(key)]
            area += 0.5 * np.linalg.norm(np.cross(b - a, c - a))
    sx, sy, sz = size
    assert area == pytest.approx(2 * (sx * sy + sy * sz + sx * sz), rel=1e-9)


def test_fem_mesh_file_is_written_at_the_start_pose(tmp_path):
    path = fem_mesh_file(SPEC, FemBagParams(divisions=(4, 3, 1)), tmp_path)
    lines = path.read_text().splitlines()
    assert lines[3] == "DATASET UNSTRUCTURED_GRID"
    n = int(lines[4].split()[1])
    pts = np.array([[float(v) for v in line.split()] for line in lines[5 : 5 + n]])
    np.testing.assert_allclose(pts.mean(axis=0), SPEC.xyz, atol=1e-9)
    # Back in the bag frame the points span the bag's size.
    X_WB = bag_pose(SPEC)
    p_B = (X_WB.inverse().rotation().matrix() @ (pts - SPEC.xyz).T).T
    np.testing.assert_allclose(p_B.max(axis=0) - p_B.min(axis=0), SPEC.size, atol=1e-9)


def test_fem_bag_registers_with_mass_and_label(tmp_path):
    builder, plant, scene_graph = _plant(0.005, "sap")
    mi, body_id = add_fem_bag(plant, SPEC, 123, FemBagParams(), tmp_path)
    plant.Finalize()
    model = plant.deformable_model()
    assert model.num_bodies() == 1
    body = model.GetBody(body_id)
    assert body.name() == "red"
    assert plant.GetModelInstanceName(mi) == "red"
    props = scene_graph.model_inspector().GetPerceptionProperties(body.geometry_id())
    assert props.GetProperty("label", "id") == RenderLabel(123)
    volume = np.prod(SPEC.size)
    assert body.config().mass_density() * volume == pytest.approx(SPEC.mass)


def test_sphere_grid_covers_the_cell_without_wide_gaps():
    r = 0.02
    grid = sphere_grid(0.14 / 3, 0.085, r, 1.2)
    xs, ys = np.unique(grid[:, 0]), np.unique(grid[:, 1])
    # Outermost spheres touch the cell's edges.
    assert xs.max() + r == pytest.approx(0.14 / 6)
    assert ys.max() + r == pytest.approx(0.085 / 2)
    assert np.all(np.diff(ys) <= 1.2 * r + 1e-12)
    assert np.all(np.diff(xs) <= 1.2 * r + 1e-12)


@pytest.mark.parametrize("cells", [1, 2, 3])
def test_lumped_bag_structure_mass_labels_and_pose(cells):
    builder, plant, scene_graph = _plant()
    mi, bodies, joints = add_lumped_bag(plant, SPEC, 105, LumpedBagParams(cells=cells))
    plant.Finalize()
    assert [b.name() for b in bodies] == [f"cell_{k}" for k in range(cells)]
    assert len(joints) == cells - 1
    context = plant.CreateDefaultContext()
    total = sum(b.CalcSpatialInertiaInBodyFrame(context).get_mass() for b in bodies)
    assert total == pytest.approx(SPEC.mass)
    inspector = scene_graph.model_inspector()
    n_spheres = 0
    for b in bodies:
        for gid in plant.GetVisualGeometriesForBody(b):
            props = inspector.GetPerceptionProperties(gid)
            assert props.GetProperty("label", "id") == RenderLabel(105)
            np.testing.assert_allclose(props.GetProperty("phong", "diffuse").rgba[:3], SPEC.color)
        n_spheres += len(plant.GetCollisionGeometriesForBody(b))
    assert n_spheres >= 2 * cells
    # At the default (flat) configuration the bag pose is the spec's start pose.
    X = lumped_bag_pose([b.EvalPoseInWorld(context) for b in bodies], SPEC.size[0])
    X_expected = bag_pose(SPEC)
    assert X.IsNearlyEqualTo(X_expected, 1e-9)
    # The cells line up along the bag's x axis, covering its length.
    p_B = [X_expected.inverse() @ b.EvalPoseInWorld(context).translation() for b in bodies]
    np.testing.assert_allclose(
        [p[0] for p in p_B], -0.07 + 0.14 / cells * (np.arange(cells) + 0.5), atol=1e-12
    )


def test_lumped_bag_pose_follows_half_the_middle_hinge():
    builder, plant, scene_graph = _plant()
    spec = BagSpec(name="b", size=[0.14, 0.085, 0.04], xyz=[0.6, 0.0, 0.1], rpy_deg=[0, 0, 0])
    mi, bodies, joints = add_lumped_bag(plant, spec, 100, LumpedBagParams(cells=2))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    joints[0].set_angle(context, 0.4)
    X = lumped_bag_pose([b.EvalPoseInWorld(context) for b in bodies], spec.size[0])
    # The base cell stays flat; the bag frame turns by half the hinge angle about y.
    angle = RollPitchYaw(X.rotation()).pitch_angle()
    assert abs(angle) == pytest.approx(0.2, abs=1e-9)


def _settled_bent_bag(bend_deg, cells=3, seconds=1.0):
    from pydrake.systems.analysis import Simulator

    from pile_retrieval.models.world import add_table

    builder, plant, scene_graph = _plant(time_step=0.003)
    add_table(plant)
    spec = BagSpec(
        name="b",
        size=[0.16, 0.11, 0.04],
        mass=0.15,
        xyz=[0.6, 0.0, 0.021],
        rpy_deg=[0, 0, 15],
        bend_deg=bend_deg,
    )
    mi, bodies, joints = add_lumped_bag(plant, spec, 101, LumpedBagParams(cells=cells), scene_graph)
    plant.Finalize()
    diagram = builder.Build()
    sim = Simulator(diagram)
    sim.AdvanceTo(seconds)
    context = plant.GetMyContextFromRoot(sim.get_context())
    return plant, scene_graph, spec, mi, bodies, joints, context


@pytest.mark.parametrize("bend_deg", [-20.0, 25.0])
def test_bent_bag_keeps_its_in_plane_bend_on_the_table(bend_deg):
    plant, scene_graph, spec, mi, bodies, joints, context = _settled_bent_bag(bend_deg)
    # One z hinge and one y hinge between each pair of cells; the knuckles' mass comes out of
    # the cells', so the bag still weighs spec.mass.
    assert len(joints) == 4
    masses = [
        plant.get_body(b).CalcSpatialInertiaInBodyFrame(context).get_mass()
        for b in plant.GetBodyIndices(mi)
    ]
    assert sum(masses) == pytest.approx(spec.mass)
    yaw = [RollPitchYaw(b.EvalPoseInWorld(context).rotation()).yaw_angle() for b in bodies]
    # Each end turns by the rest bend away from the centre cell, the ends towards the bag's
    # +y for a positive bend: the cell centres bow to +y (B) when bend > 0.
    np.testing.assert_allclose(np.degrees(np.diff(yaw)), [bend_deg, bend_deg], atol=1.5)
    X_WB = lumped_bag_pose([b.EvalPoseInWorld(context) for b in bodies], spec.size[0])
    p_B = np.array([X_WB.inverse() @ b.EvalPoseInWorld(context).translation() for b in bodies])
    assert np.sign(p_B[0, 1]) == np.sign(p_B[2, 1]) == np.sign(bend_deg)
    assert abs(p_B[0, 1]) > 0.005
    # Resting flat on the table (the cells' own spheres do not push each other apart).
    for b in bodies:
        assert b.EvalPoseInWorld(context).translation()[2] == pytest.approx(0.02, abs=0.003)
    # The knuckles' mitre blocks render with the bag's label.
    inspector = scene_graph.model_inspector()
    knuckles = [
        plant.get_body(b)
        for b in plant.GetBodyIndices(mi)
        if plant.get_body(b).name().startswith("knuckle_")
    ]
    assert len(knuckles) == 2
    for k in knuckles:
        (gid,) = plant.GetVisualGeometriesForBody(k)
        assert inspector.GetPerceptionProperties(gid).GetProperty("label", "id") == RenderLabel(101)


def test_straight_bag_has_no_in_plane_hinges_and_bent_bag_needs_the_scene_graph():
    builder, plant, scene_graph = _plant()
    mi, bodies, joints = add_lumped_bag(plant, SPEC, 100, LumpedBagParams(cells=3))
    assert len(joints) == 2 and all("hinge_z" not in j.name() for j in joints)
    n_instances, n_bodies = plant.num_model_instances(), plant.num_bodies()
    bent = BagSpec(name="c", size=[0.16, 0.11, 0.04], bend_deg=15.0)
    with pytest.raises(ValueError, match="scene graph"):
        add_lumped_bag(plant, bent, 101, LumpedBagParams(cells=3))
    too_much = BagSpec(name="d", size=[0.16, 0.11, 0.04], bend_deg=60.0)
    with pytest.raises(ValueError, match="exceeds the in-plane hinge travel"):
        add_lumped_bag(plant, too_much, 102, LumpedBagParams(cells=3), scene_graph)
    # A refused bag adds nothing to the plant.
    assert (plant.num_model_instances(), plant.num_bodies()) == (n_instances, n_bodies)


def test_lumped_bag_pose_of_an_even_bent_bag_turns_by_half_the_middle_hinges():
    builder, plant, scene_graph = _plant()
    spec = BagSpec(
        name="b", size=[0.14, 0.085, 0.04], xyz=[0.6, 0.0, 0.1], rpy_deg=[0, 0, 0], bend_deg=20.0
    )
    mi, bodies, joints = add_lumped_bag(plant, spec, 100, LumpedBagParams(cells=2), scene_graph)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    X = lumped_bag_pose([b.EvalPoseInWorld(context) for b in bodies], spec.size[0])
    # Cell 0 is the child, turned by -20 deg about z from the base cell; the bag frame by half.
    rpy = RollPitchYaw(X.rotation())
    assert np.degrees(rpy.yaw_angle()) == pytest.approx(-10.0, abs=1e-6)
    assert abs(rpy.pitch_angle()) < 1e-9
