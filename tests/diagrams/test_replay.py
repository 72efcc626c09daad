"""The replay's pure parts with known answers (visibility schedules, region colors and clouds,
ribbons, FEM surfaces and keyframes), the FEM sampler as a system, and what save_replay's
additions put into a StaticHtml: hidden groups whose "visible" the animation toggles."""

import base64
import re

import numpy as np
import pytest
from pydrake.geometry import (
    ConvertVolumeToSurfaceMesh,
    GeometryConfigurationVector,
    GeometryId,
    Meshcat,
    MeshcatParams,
    VolumeElement,
    VolumeMesh,
)
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from pile_retrieval.diagrams import replay
from pile_retrieval.diagrams.recording import Capture
from pile_retrieval.models.bags import box_tet_mesh
from pile_retrieval.systems.grasping import Grasp
from pile_retrieval.systems.plan_types import NboDetails, PlanDecision
from pile_retrieval.systems.registration import TargetEstimate
from pile_retrieval.systems.segmentation_types import Region, Segmentation


def test_each_interval_is_visible_from_its_start_until_the_next():
    assert replay.visibility_keyframes([25, 250, 400]) == [
        [(0, False), (25, True), (250, False)],
        [(0, False), (250, True), (400, False)],
        [(0, False), (400, True)],
    ]
    # Starting at frame 0 needs no hidden key; an empty interval (two starts on one frame)
    # stays hidden; no intervals, no keys.
    assert replay.visibility_keyframes([0, 10]) == [
        [(0, True), (10, False)],
        [(0, False), (10, True)],
    ]
    assert replay.visibility_keyframes([5, 5, 9]) == [
        [(0, False)],
        [(0, False), (5, True), (9, False)],
        [(0, False), (9, True)],
    ]
    assert replay.visibility_keyframes([]) == []


def test_region_colors_are_tab20_like_the_step_figures():
    assert replay.region_colors(3).tolist() == [[31, 119, 180], [174, 199, 232], [255, 127, 14]]
    c = replay.region_colors(21)
    assert c.dtype == np.uint8 and (c[20] == c[0]).all()  # tab20 repeats after 20


def test_srgb_colors_are_linearised_for_three_js():
    lin = replay.srgb_to_linear([[0, 255, 188], [10, 128, 64]])
    # sRGB 188/255 is linear 0.5; below 0.04045 the curve is linear (10/255 / 12.92).
    assert lin.tolist() == [[0, 255, 128], [1, 55, 13]]


def test_a_cloud_is_thinned_per_region_lifted_and_colored_by_region():
    # Region 0: a 2 cm x 1 cm patch sampled every 1 mm, clear of the 4 mm cells' edges;
    # region 1: three points, two of them in one cell.
    u, v = np.meshgrid(np.arange(0, 0.02, 0.001), np.arange(0, 0.01, 0.001))
    r0 = np.column_stack([u.ravel() + 0.5005, v.ravel() + 0.0005, np.full(u.size, 0.04)])
    r1 = np.array([[0.701, 0.101, 0.02], [0.7012, 0.101, 0.02], [0.711, 0.101, 0.02]])
    xyz, rgb = replay.region_cloud([r0, r1], spacing=0.004, lift=0.003)
    # 0.02 / 0.004 = 5 columns, 0.01 / 0.004 -> 3 rows (cells 0, 1, 2): 15; region 1: two cells.
    assert len(xyz) == 15 + 2 and rgb.shape == (17, 3)
    assert (rgb[:15] == [31, 119, 180]).all() and (rgb[15:] == [174, 199, 232]).all()
    assert np.allclose(xyz[:15, 2], 0.043) and np.allclose(xyz[15:, 2], 0.023)
    assert replay.region_cloud([np.zeros((0, 3))])[0].shape == (0, 3)


def test_thin_xy_keeps_the_first_point_of_each_cell():
    p = np.array([[0.001, 0.001, 0], [0.003, 0.002, 1], [0.005, 0.001, 2], [0.001, 0.0045, 3]])
    assert replay.thin_xy(p, 0.004).tolist() == [0, 2, 3]


def test_a_ribbon_follows_a_closed_square_at_its_width():
    square = np.array([[0, 0, 0.1], [1, 0, 0.1], [1, 1, 0.1], [0, 1, 0.1]], float)
    v, f = replay.ribbon(square, width=0.1, closed=True, lift=0.01)
    assert v.shape == (16, 3) and f.shape == (8, 3)
    assert np.allclose(v[:, 2], 0.11)
    a, b, c = (v[f[:, k]] for k in range(3))
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert np.isclose(areas.sum(), 4 * 1.0 * 0.1)
    # The first segment (along x at y = 0) spans y = -0.05 .. 0.05.
    assert np.allclose(sorted(v[:4, 1]), [-0.05, -0.05, 0.05, 0.05])
    # Open: three segments; degenerate segments are skipped.
    assert replay.ribbon(square, closed=False)[1].shape == (6, 3)
    assert replay.ribbon(np.zeros((3, 3)))[0].shape == (0, 3)


def _box_faces_and_normals(verts, tets):
    ids, faces = replay.surface_of_tets(verts, tets)
    p = verts[ids]
    a, b, c = (p[faces[:, k]] for k in range(3))
    return ids, faces, np.cross(b - a, c - a), (a + b + c) / 3


@pytest.mark.parametrize("flip", [False, True])
def test_the_surface_of_a_bag_mesh_is_its_box_wound_outwards(flip):
    size = (0.14, 0.085, 0.04)
    verts, tets = box_tet_mesh(size, (4, 2, 2))
    if flip:  # negatively oriented tetrahedra give the same outward surface
        tets = tets[:, [0, 2, 1, 3]]
    ids, faces, n, centres = _box_faces_and_normals(verts, tets)
    # 5 x 3 x 3 = 45 vertices, 3 of them inside; 2 triangles per boundary square.
    assert len(ids) == 42 and len(faces) == 2 * 2 * (4 * 2 + 4 * 2 + 2 * 2)
    area = 0.5 * np.linalg.norm(n, axis=1).sum()
    lx, ly, lz = size
    assert np.isclose(area, 2 * (lx * ly + lx * lz + ly * lz))
    assert (np.einsum("ij,ij->i", n, centres) > 0).all()  # out of the box (centred at 0)
    # Drake's own boundary of the same mesh has as many triangles.
    mesh = VolumeMesh([VolumeElement(*map(int, t)) for t in tets], list(verts))
    assert ConvertVolumeToSurfaceMesh(mesh).num_triangles() == len(faces)


def test_fem_keyframes_are_registered_where_the_mesh_moved():
    p0 = np.zeros((4, 3))
    moves = [0.0, 0.001, 0.0025, 0.003, 0.01, 0.0101]
    positions = [p0 + [dx, 0, 0] for dx in moves]
    assert replay.moved_keyframes(positions, tolerance=0.002) == [0, 2, 4]
    assert replay.moved_keyframes([]) == []


def _grasp(x, y, z_top):
    c = np.array(
        [[x - 0.01, y - 0.05], [x + 0.01, y - 0.05], [x + 0.01, y + 0.05], [x - 0.01, y + 0.05]]
    )
    return Grasp(
        RigidTransform([x, y, z_top]), 0.1, x, y, 0.0, 0.08, 1.0, 1.0, z_top=z_top, corners_W=c
    )


def _capture(t, with_estimate=True):
    """A decision's capture by hand: two regions, T_e, *BBox and a grasp."""
    mask = np.zeros((4, 4), bool)
    regions = [
        Region(
            0, mask, np.array([[0.6, 0.0, 0.04], [0.62, 0.0, 0.04]]), np.zeros((0, 3)), np.zeros(3)
        ),
        Region(1, mask, np.array([[0.5, 0.1, 0.02]]), np.zeros((0, 3)), np.zeros(3)),
    ]
    te = None
    if with_estimate:
        outline = np.array(
            [[0.55, -0.04, 0.04], [0.65, -0.04, 0.04], [0.65, 0.04, 0.04], [0.55, 0.04, 0.04]]
        )
        te = TargetEstimate(points=outline, outline=outline, method="icp")
    d = PlanDecision(
        planner="nbo",
        region_index=1,
        grasp=_grasp(0.5, 0.1, 0.02),
        nbo=NboDetails(best_bbox=_grasp(0.6, 0.0, 0.04) if with_estimate else None),
    )
    return Capture(
        t=t,
        decision=d,
        decide_ms=1.0,
        bags={},
        on_top=set(),
        segmentation=Segmentation(regions=regions, target_index=0),
        target_estimate=te,
    )


def test_a_decisions_overlays_are_its_cloud_estimate_and_boxes():
    ovs = {o.name: o for o in replay.decision_overlays(_capture(1.0))}
    assert list(ovs) == ["cloud", "target_estimate", "best_bbox", "grasp"]
    assert ovs["cloud"].rgb.tolist() == [[31, 119, 180], [31, 119, 180], [174, 199, 232]]
    assert ovs["cloud"].faces is None
    for name, color in (
        ("target_estimate", replay.YELLOW),
        ("best_bbox", replay.TEAL),
        ("grasp", replay.BLUE),
    ):
        assert ovs[name].rgba == (*color, 1.0) and len(ovs[name].faces) == 8
    # Boxes float above the estimate, the estimate above the cloud, all above what they mark.
    z = {n: ovs[n].vertices[:, 2].min() for n in ovs}
    assert 0.02 < z["grasp"] - 3 * replay.LIFT + 1e-9 and z["best_bbox"] > z["target_estimate"]
    assert z["target_estimate"] > 0.04 and ovs["cloud"].vertices[:2, 2].min() > 0.04
    # Without T_e and *BBox (a target taken at once): the cloud and the grasp only.
    names = [o.name for o in replay.decision_overlays(_capture(1.0, with_estimate=False))]
    assert names == ["cloud", "grasp"]


def test_the_sampler_keeps_the_vertices_every_period():
    g = GeometryId.get_new_id()
    bag = replay.FemBag("red", g, (1, 0, 0, 1), np.arange(2), np.zeros((0, 3), np.int32))
    builder = DiagramBuilder()
    sampler = builder.AddSystem(replay.DeformableSampler([bag], period=0.1))
    diagram = builder.Build()
    sim = Simulator(diagram)
    q = GeometryConfigurationVector()
    q.set_value(g, np.arange(6.0))
    sampler.GetInputPort("deformable_positions").FixValue(
        sampler.GetMyMutableContextFromRoot(sim.get_mutable_context()), q
    )
    sim.AdvanceTo(0.35)
    assert [round(t, 6) for t, _ in sampler.samples] == [0.0, 0.1, 0.2, 0.3]
    assert sampler.samples[-1][1]["red"].tolist() == [[0, 1, 2], [3, 4, 5]]


def _commands(html: str) -> list:
    """The msgpack commands of a Meshcat StaticHtml, decoded."""
    msgpack = pytest.importorskip("msgpack")
    return [
        msgpack.unpackb(base64.b64decode(m), strict_map_key=False)
        for m in re.findall(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)", html)
    ]


def test_decision_groups_are_hidden_live_and_shown_by_the_animation():
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    meshcat.StartRecording(frames_per_second=25.0, set_visualizations_while_recording=False)
    meshcat.StopRecording()
    animation = meshcat.get_mutable_recording()
    paths = replay.add_perception(
        meshcat,
        animation,
        [(1, 1.0, _capture(1.0)), (2, 2.0, None), (3, 4.0, _capture(4.0, False))],
    )
    assert paths == ["/perception/decision_1", "/perception/decision_3"]
    meshcat.PublishRecording()
    cmds = _commands(meshcat.StaticHtml())
    live = {
        c["path"]: c["value"]
        for c in cmds
        if c["type"] == "set_property" and c.get("property") == "visible"
    }
    assert live["/perception/decision_1"] is False and live["/perception/decision_3"] is False
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {
        "/perception/decision_1/cloud",
        "/perception/decision_1/target_estimate",
        "/perception/decision_1/best_bbox",
        "/perception/decision_1/grasp",
        "/perception/decision_3/cloud",
        "/perception/decision_3/grasp",
    } <= objects
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    tracks = {a["path"]: a["clip"]["tracks"] for a in anim["animations"]}
    (vis1,) = tracks["/perception/decision_1"]
    assert vis1["name"] == ".visible" and vis1["type"] == "boolean"
    assert [(k["time"], k["value"]) for k in vis1["keys"]] == [(0, False), (25, True), (100, False)]
    assert [(k["time"], k["value"]) for k in tracks["/perception/decision_3"][0]["keys"]] == [
        (0, False),
        (100, True),
    ]


def test_the_view_looks_at_the_pile_middle_from_above_the_far_edge():
    W, H = 1024, 768
    (c,) = replay.view_pixel([replay.VIEW_TARGET], W, H)
    assert np.allclose(c, [W / 2, H / 2])
    # The place (-y) is left of the drop bin (+y) and the near edge of the pile is lower.
    place, drop, near, far = replay.view_pixel(
        [[0.3, -0.45, 0], [0.3, 0.45, 0], [0.78, 0, 0], [0.42, 0, 0]], W, H
    )
    assert place[0] < W / 2 < drop[0] and near[1] > H / 2 > far[1]
    assert (0 < place).all() and place[0] < W and place[1] < H  # both in the picture


def test_fem_meshes_are_registered_at_keyframes_and_the_static_drawing_hidden():
    verts, tets = box_tet_mesh((0.14, 0.085, 0.04), (2, 2, 2))
    ids, faces = replay.surface_of_tets(verts, tets)
    bag = replay.FemBag("red", GeometryId.get_new_id(), (0.8, 0.1, 0.1, 1.0), ids, faces)
    sampler = replay.DeformableSampler([bag])
    # At rest, then lifted 5 cm at 0.2 s, then at rest again.
    sampler.samples = [(0.1 * i, {"red": verts + [0, 0, 0.05 * (i >= 2)]}) for i in range(5)]
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    meshcat.StartRecording(frames_per_second=25.0, set_visualizations_while_recording=False)
    meshcat.StopRecording()
    n = replay.add_fem_keyframes(
        meshcat, meshcat.get_mutable_recording(), replay.Replay(None, sampler, [bag])
    )
    assert n == 2
    meshcat.PublishRecording()
    cmds = _commands(meshcat.StaticHtml())
    objects = {c["path"] for c in cmds if c["type"] == "set_object"}
    assert {"/fem_bags/red/00000", "/fem_bags/red/00002"} <= objects
    live = {
        c["path"]: c["value"]
        for c in cmds
        if c["type"] == "set_property" and c.get("property") == "visible"
    }
    assert live[replay.VISUALIZER_DEFORMABLES] is False and live["/fem_bags/red/00002"] is False
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    keys = {
        a["path"]: [(k["time"], k["value"]) for k in a["clip"]["tracks"][0]["keys"]]
        for a in anim["animations"]
    }
    assert keys["/fem_bags/red/00000"] == [(0, True), (5, False)]
    assert keys["/fem_bags/red/00002"] == [(0, False), (5, True)]


def test_an_fem_episode_records_its_bags_surfaces_and_a_lumped_one_needs_no_sampler():
    from pile_retrieval.diagrams.episode import build_episode
    from pile_retrieval.diagrams.scenario import SCENARIO_DIR
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    s = load_scenario(
        SCENARIO_DIR / "single_visible.yaml",
        ["bag_model=fem", "planner.name=scripted", "station.render=false"],
    )
    ep = build_episode(s, meshcat, figures=False)
    assert [b.name for b in ep.replay.fem_bags] == [b.name for b in s.bags]
    red = ep.replay.fem_bags[0]
    assert red.rgba == (*s.bags[0].color, 1.0)
    assert len(red.faces) == 80 and len(red.surface_ids) == 42  # fem_bag.divisions 4 x 2 x 2
    conn = {
        (i.get_name(), i.get_input_port(k).get_name()): (
            o.get_name(),
            o.get_output_port(m).get_name(),
        )
        for (i, k), (o, m) in ep.diagram.connection_map().items()
    }
    assert conn[("fem_sampler", "deformable_positions")] == ("station", "deformable_positions")
    assert ep.replay.sampler.num_output_ports() == 0  # a side branch
    lumped = build_episode(
        load_scenario(
            SCENARIO_DIR / "single_visible.yaml", ["planner.name=scripted", "station.render=false"]
        ),
        meshcat,
        figures=False,
    )
    assert lumped.replay.sampler is None and lumped.replay.fem_bags == []


def _actions() -> list:
    """A pick, a push from 1 s to 3 s, a push refused as unreachable, a push from 4 s to 4.01 s."""
    from pile_retrieval.systems.pick_interface import PickRequest, PickStatus
    from pile_retrieval.systems.push_action import PushRequest, PushStatus
    from pile_retrieval.systems.supervisor import ActionEntry

    def push(t0, t1, outcome="done", direction=(0.0, 2.0)):
        req = PushRequest(id=1, p_W_start=np.array([0.6, 0.0, 0.03]), direction=np.array(direction))
        req.distance = 0.05
        return ActionEntry(2, req, PushStatus(outcome=outcome, t_start=t0, t_end=t1))

    return [
        ActionEntry(1, PickRequest(), PickStatus(outcome="done", t_start=0.2, t_end=0.9)),
        push(1.0, 3.0),
        push(3.2, 3.2, "unreachable"),
        push(4.0, 4.01, "blocked", (1.0, 0.0)),
    ]


def test_push_paths_and_their_intervals():
    paths = replay.push_paths(_actions())
    assert [(j, t0, t1) for j, _, t0, t1 in paths] == [(2, 1.0, 3.0), (4, 4.0, 4.01)]
    assert paths[0][1] == pytest.approx(np.array([[0.6, 0.0, 0.03], [0.6, 0.05, 0.03]]))
    assert paths[1][1][1] == pytest.approx([0.65, 0.0, 0.03])
    # Shown from start to stop; a push shorter than a frame is shown for one.
    assert replay.interval_keyframes([(25, 75), (100, 100), (0, 3)]) == [
        [(0, False), (25, True), (75, False)],
        [(0, False), (100, True), (101, False)],
        [(0, True), (3, False)],
    ]


def test_push_paths_are_hidden_live_and_shown_during_the_push():
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    meshcat.StartRecording(frames_per_second=25.0, set_visualizations_while_recording=False)
    meshcat.StopRecording()
    paths = replay.add_pushes(meshcat, meshcat.get_mutable_recording(), _actions())
    assert paths == ["/pushes/action_2", "/pushes/action_4"]
    meshcat.PublishRecording()
    cmds = _commands(meshcat.StaticHtml())
    assert {"/pushes/action_2", "/pushes/action_4"} <= {
        c["path"] for c in cmds if c["type"] == "set_object"
    }
    live = {
        c["path"]: c["value"]
        for c in cmds
        if c["type"] == "set_property" and c.get("property") == "visible"
    }
    assert live["/pushes/action_2"] is False and live["/pushes/action_4"] is False
    (anim,) = [c for c in cmds if c["type"] == "set_animation"]
    keys = {
        a["path"]: [(k["time"], k["value"]) for k in a["clip"]["tracks"][0]["keys"]]
        for a in anim["animations"]
    }
    assert keys["/pushes/action_2"] == [(0, False), (25, True), (75, False)]
    assert keys["/pushes/action_4"] == [(0, False), (100, True), (101, False)]
