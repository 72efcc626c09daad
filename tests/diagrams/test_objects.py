"""Household objects in scenarios and in the station: loading, physics, rendering, truth, and
the object target's pose estimate on a rendered frame."""

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from pydrake.systems.analysis import Simulator

from pile_retrieval.diagrams.perception_config import segmenter_setup
from pile_retrieval.diagrams.scenario import ScenarioError
from pile_retrieval.diagrams.scenario_loader import load_scenario_text
from pile_retrieval.diagrams.station import MakeStation
from pile_retrieval.systems.camera import intrinsics
from pile_retrieval.systems.object_pose import ObjectPoseConfig, estimate_object_pose, object_model
from pile_retrieval.truth.bag_state import bag_states, layouts_of

OBJECTS = Path(__file__).resolve().parents[2] / "models" / "objects"
BASE = {
    "name": "objects",
    "target": "mug",
    "task": "pour",
    "place": [0.30, -0.45, 0.05],
    "objects": [
        {
            "spec": str(OBJECTS / "mug_b.yaml"),
            "name": "mug",
            "xyz": [0.60, 0.0, 0.0],
            "rpy_deg": [0, 0, 90],
        }
    ],
    "bags": [
        {
            "name": "blue",
            "color": [0.1, 0.25, 0.8],
            "size": [0.14, 0.085, 0.04],
            "mass": 0.12,
            "xyz": [0.60, -0.15, 0.021],
        }
    ],
}


def _load(**changes):
    raw = yaml.safe_load(yaml.safe_dump(BASE))
    raw.update(changes)
    return load_scenario_text(yaml.safe_dump(raw), "objects.yaml")


def _settled(scenario, seconds=0.6):
    h = MakeStation(scenario)
    sim = Simulator(h.diagram)
    ctx = sim.get_mutable_context()
    h.diagram.GetInputPort("iiwa.position").FixValue(ctx, scenario.station.initial_iiwa_q)
    h.diagram.GetInputPort("gripper.position").FixValue(ctx, [scenario.station.initial_opening])
    sim.Initialize()
    sim.AdvanceTo(seconds)
    return h, ctx


@pytest.mark.parametrize(
    "change, says",
    [
        (dict(task="juggle"), "field 'task' is 'juggle', which the target's spec"),
        (dict(target="blue"), "field 'task' is 'pour', but the target 'blue' is a bag"),
        (dict(target="cup"), "field 'target' is 'cup', which names no bag or object"),
        (dict(objects=[{"spec": "nope.yaml", "name": "mug"}]), "field 'objects[0].spec'"),
        (
            dict(objects=[{"spec": str(OBJECTS / "mug_b.yaml"), "name": "blue"}]),
            "field 'objects[0].name': 'blue' names a bag or object already",
        ),
        (
            dict(
                objects=[
                    {"spec": str(OBJECTS / "mug_b.yaml"), "name": "mug", "xyz": [0.2, 0.0, 0.0]}
                ]
            ),
            "lies outside the pile area",
        ),
        # Upside down at z = 0: its collision pieces reach 10 cm into the table (it fell through).
        (
            dict(
                objects=[
                    {
                        "spec": str(OBJECTS / "mug_b.yaml"),
                        "name": "mug",
                        "xyz": [0.6, 0.0, 0.0],
                        "rpy_deg": [180, 0, 0],
                    }
                ]
            ),
            "field 'objects[0].xyz': object 'mug' spawns 105 mm into the table",
        ),
        # Into the blue bag's spawn box.
        (
            dict(
                objects=[
                    {"spec": str(OBJECTS / "mug_b.yaml"), "name": "mug", "xyz": [0.60, -0.10, 0.0]}
                ]
            ),
            "fields 'objects[0].xyz' and 'bags[0].xyz': object 'mug' and bag 'blue' spawn",
        ),
    ],
)
def test_bad_object_entries_are_one_line(change, says):
    with pytest.raises(ScenarioError) as e:
        _load(**change)
    assert says in str(e.value) and "\n" not in str(e.value), str(e.value)


def _spec_with_mesh(tmp_path, lines, name="m") -> str:
    (tmp_path / f"{name}.obj").write_text("\n".join(lines) + "\n")
    spec = yaml.safe_load((OBJECTS / "mug_b.yaml").read_text())
    spec["mesh"] = f"{name}.obj"
    (tmp_path / f"{name}.yaml").write_text(yaml.safe_dump(spec))
    return str(tmp_path / f"{name}.yaml")


def test_a_mesh_in_millimetres_or_without_volume_is_one_line(tmp_path):
    mug = (OBJECTS / "mug_b.obj").read_text().splitlines()
    mm = [
        " ".join(["v"] + [str(1000 * float(t)) for t in ln.split()[1:]])
        if ln.startswith("v ")
        else ln
        for ln in mug
    ]
    with pytest.raises(
        ScenarioError, match=r"object 'mug' is 126 x 90 x 105 m, larger than the pile area"
    ):
        _load(
            objects=[
                {"spec": _spec_with_mesh(tmp_path, mm, "mm"), "name": "mug", "xyz": [0.6, 0.0, 0.0]}
            ]
        )
    # A flat square sheet, tilted across the mug's task parts: Drake could make no body of it.
    flat = [
        "v -0.1 -0.1 0.04",
        "v 0.1 -0.1 0.04",
        "v 0.1 0.1 0.1",
        "v -0.1 0.1 0.1",
        "v 0 0 0.07",
        "f 1 2 5",
        "f 2 3 5",
        "f 3 4 5",
        "f 4 1 5",
    ]
    spec = _spec_with_mesh(tmp_path, flat, "flat")
    with pytest.raises(ScenarioError) as e:
        _load(objects=[{"spec": spec, "name": "mug", "xyz": [0.6, 0.0, 0.0]}])
    assert str(e.value).startswith(
        f"objects.yaml: field 'objects[0].spec': {spec}: field "
        "'mesh': the convex decomposition found no solid piece"
    )


def test_saved_demonstrations_of_another_task_object_or_format_are_one_line(tmp_path):
    from pile_retrieval.diagrams.demo_scene import Demonstrations, save_demonstrations

    def saved(name, obj, task):
        d = Demonstrations(
            obj,
            task,
            [np.zeros((3, 3), np.float32)] * 2,
            np.stack([np.eye(4)] * 2),
            np.zeros((2, 3)),
            np.stack([np.eye(4)] * 2),
        )
        save_demonstrations(tmp_path / name, d, key="k")
        return str(tmp_path / name)

    (tmp_path / "garbage.npz").write_bytes(b"not a zip")
    mug = {
        "spec": str(OBJECTS / "mug_b.yaml"),
        "name": "mug",
        "xyz": [0.60, 0.0, 0.0],
        "rpy_deg": [0, 0, 90],
    }
    for path, says in (
        (str(tmp_path / "garbage.npz"), "is not a demonstration set"),
        (saved("stir.npz", "mug_b", "stir"), "of task 'stir'; the scenario's task is 'pour'"),
        (saved("cup.npz", "cup", "pour"), "of object 'cup', not of 'mug_b'"),
    ):
        with pytest.raises(ScenarioError) as e:
            _load(objects=[dict(mug, demonstrations=path)])
        assert "field 'objects[0].demonstrations'" in str(e.value) and says in str(e.value)
    assert _load(objects=[dict(mug, demonstrations=saved("ok.npz", "mug_b", "pour"))])


def test_the_demonstration_cache_is_written_whole_and_a_broken_one_is_recorded_again(
    tmp_path, monkeypatch
):
    """Two sweep workers record the same demonstrations at once: the cache file appears whole
    (written to a file of the writer's own, then renamed), and a cache file that is not whole
    (left by a crash) is recorded again rather than read."""
    from pile_retrieval.diagrams import demo_scene
    from pile_retrieval.models.household import load_object_spec

    spec = load_object_spec(OBJECTS / "mug_b.yaml")
    made = demo_scene.Demonstrations(
        "mug_b",
        "pour",
        [np.ones((4, 3), np.float32)] * 3,
        np.stack([np.eye(4)] * 3),
        np.zeros((3, 3)),
        np.stack([np.eye(4)] * 3),
    )
    recorded = []
    monkeypatch.setattr(
        demo_scene, "record_demonstrations", lambda *a, **k: recorded.append(1) or made
    )
    cfg = demo_scene.DemoConfig()
    path = tmp_path / "mug_b__pour.npz"
    path.write_bytes(b"PK\x03\x04 half a zip")
    d = demo_scene.cached_demonstrations(spec, "pour", cfg, tmp_path)
    assert len(recorded) == 1 and len(d.clouds) == 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mug_b__pour.npz"]  # no temp file
    again = demo_scene.cached_demonstrations(spec, "pour", cfg, tmp_path)
    assert len(recorded) == 1 and len(again.clouds) == 3  # read from the cache


def test_nbo_task_needs_an_object_target_with_a_task():
    with pytest.raises(ScenarioError, match="'nbo-task', which needs an object target"):
        _load(task=None, planner={"name": "nbo-task"})


def test_spec_paths_are_relative_to_the_scenario_file(tmp_path):
    (tmp_path / "objects").mkdir()
    for f in ("mug_b.yaml", "mug_b.obj"):
        shutil.copy(OBJECTS / f, tmp_path / "objects" / f)
    raw = yaml.safe_load(yaml.safe_dump(BASE))
    raw["objects"][0]["spec"] = "objects/mug_b.yaml"
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(raw))
    from pile_retrieval.diagrams.scenario_loader import load_scenario

    s = load_scenario(tmp_path / "s.yaml")
    assert s.objects[0].spec == str((tmp_path / "objects" / "mug_b.yaml").resolve())


@pytest.mark.slow
def test_an_object_mesh_without_normals_loads_settles_and_renders(tmp_path):
    lines = [
        ln for ln in (OBJECTS / "mug_b.obj").read_text().splitlines() if not ln.startswith("vn ")
    ]
    lines = [
        " ".join(t.split("//")[0] for t in ln.split()) if ln.startswith("f ") else ln
        for ln in lines
    ]
    (tmp_path / "bare.obj").write_text("\n".join(lines) + "\n")
    spec = yaml.safe_load((OBJECTS / "mug_b.yaml").read_text())
    spec["mesh"] = "bare.obj"
    (tmp_path / "bare.yaml").write_text(yaml.safe_dump(spec))
    s = _load(
        objects=[
            {
                "spec": str(tmp_path / "bare.yaml"),
                "name": "mug",
                "xyz": [0.60, 0.0, 0.0],
                "rpy_deg": [0, 0, 90],
            }
        ]
    )
    h, ctx = _settled(s)
    label = h.diagram.GetOutputPort("camera.label_image").Eval(ctx).data[:, :, 0]
    assert (label == h.bag_labels["mug"]).sum() > 500  # the camera sees it
    mug = bag_states(layouts_of(h), h.diagram.GetOutputPort("body_poses").Eval(ctx))["mug"]
    assert mug.is_object and abs(mug.bottom_z) < 0.004  # it stands on the table
    assert mug.X_WO.rotation().matrix()[2, 2] > 0.999  # upright


def _posed_from_a_rendered_frame(s, seconds=0.6, cfg=None):
    """(the mug's TargetEstimate from the settled scenario's rendered frame, its true state)."""
    h, ctx = _settled(s, seconds)
    rgb = h.diagram.GetOutputPort("camera.color_image").Eval(ctx).data
    depth = h.diagram.GetOutputPort("camera.depth_image").Eval(ctx).data[:, :, 0]
    seg = segmenter_setup(s).segment(rgb, depth, h.X_WC)
    assert seg.target_index is not None
    cam = s.camera
    te = estimate_object_pose(
        object_model(s.object_spec("mug").mesh),
        seg.regions[seg.target_index].points,
        depth,
        h.X_WC,
        intrinsics(cam.width, cam.height, cam.fov_y_deg),
        cfg or ObjectPoseConfig(),
    )
    truth = bag_states(layouts_of(h), h.diagram.GetOutputPort("body_poses").Eval(ctx))["mug"]
    return te, truth


def test_the_object_targets_pose_is_estimated_from_a_rendered_frame():
    te, truth = _posed_from_a_rendered_frame(_load())
    X_t, X_e = truth.X_WO.GetAsMatrix4(), te.X_WO
    assert np.linalg.norm(X_e[:3, 3] - X_t[:3, 3]) < 0.01
    yaw_err = np.degrees(np.arccos(np.clip((np.trace(X_t[:3, :3].T @ X_e[:3, :3]) - 1) / 2, -1, 1)))
    assert yaw_err < 10.0, yaw_err  # the handle in view: no doubt which way it points


def test_a_mug_on_its_side_is_posed_the_right_way_round():
    """A toppled mug (lying on its side, its handle up): the leaning starts find its axis (the
    upright and global starts alone were 90 deg off here: object_pose's tilt_*)."""
    mug = dict(BASE["objects"][0], xyz=[0.62, 0.02, 0.047], rpy_deg=[0, -90, 0])
    te, truth = _posed_from_a_rendered_frame(_load(objects=[mug]), seconds=1.0)
    z_t = truth.X_WO.GetAsMatrix4()[:3, 2]
    assert abs(z_t[2]) < 0.1  # it lies on its side
    err = np.degrees(np.arccos(np.clip(te.X_WO[:3, 2] @ z_t, -1, 1)))
    assert err < 10.0, (err, te.message)
    assert np.linalg.norm(te.X_WO[:3, 3] - truth.X_WO.translation()) < 0.01
