"""The sensor model (diagrams/sensor_model.py): axial noise against its formula on flat planes,
invalid pixels along a step edge and in the projector's shadow, quantization to disparity
levels, the same seed drawing the same image, the ideal camera as the identity, color noise
and the calibration draw."""

import dataclasses

import numpy as np
import pytest

from pile_retrieval.diagrams.sensor_model import (
    PRESETS,
    SensorModel,
    SensorNoise,
    axial_sigma,
    calibration_offset,
    frame_rng,
    noisy_color,
    noisy_depth,
    quantize_disparity,
    resolve_noise,
    shadow_mask,
)
from pile_retrieval.systems.camera import intrinsics

H, W = 120, 160
K = intrinsics(W, H, 45.0)


def plane(z: float) -> np.ndarray:
    return np.full((H, W, 1), z, np.float32)


def step(z_near: float, z_far: float, col: int) -> np.ndarray:
    """Depth z_far left of column `col`, z_near from it on."""
    d = np.full((H, W), z_far, np.float32)
    d[:, col:] = z_near
    return d


def test_axial_formulas_known_values():
    k = PRESETS["kinect_v2"]
    assert axial_sigma(0.4, k) == pytest.approx(0.0012)
    assert axial_sigma(1.4, k) == pytest.approx(0.0012 + 0.0019)
    d = PRESETS["d435"]
    assert axial_sigma(1.0, d) == pytest.approx(0.08 / (447.0 * 0.05))


@pytest.mark.parametrize("preset", ["d435", "kinect_v2"])
@pytest.mark.parametrize("z", [0.6, 0.9, 1.2])
def test_depth_std_on_a_flat_plane_matches_the_model(preset, z):
    # Quantization off: the spread is the axial model's alone.
    m = dataclasses.replace(PRESETS[preset], disparity_step_px=0.0, depth_step=0.0)
    out = noisy_depth(plane(z), m, frame_rng(3, 0.0), K)[:, :, 0]
    good = out[out > 0]
    assert good.size > 0.9 * H * W
    assert np.std(good) == pytest.approx(float(axial_sigma(z, m)), rel=0.10)
    assert np.mean(good) == pytest.approx(z, abs=3 * float(axial_sigma(z, m)) / np.sqrt(good.size))


def test_full_preset_std_within_ten_percent_at_one_metre():
    # With quantization on (1 mm depth unit, 1/32 px disparity) the spread still follows it.
    m = PRESETS["d435"]
    out = noisy_depth(plane(1.2), m, frame_rng(4, 0.0), K)[:, :, 0]
    assert np.std(out[out > 0]) == pytest.approx(float(axial_sigma(1.2, m)), rel=0.10)


def test_quantization_to_disparity_levels_then_millimetres():
    m = SensorModel(focal_px=500.0, baseline=0.1, disparity_step_px=0.125)
    z = quantize_disparity(np.linspace(0.5, 1.5, 101), m)
    d = 50.0 / z
    assert np.allclose(d / 0.125, np.rint(d / 0.125))
    # At 1 m one disparity step is z^2 step / (f b) = 2.5 mm: depths fall on few levels.
    assert len(np.unique(quantize_disparity(np.linspace(0.999, 1.001, 50), m))) == 1
    mm = quantize_disparity(np.array([0.12345]), SensorModel(depth_step=0.001))
    assert mm[0] == pytest.approx(0.123)


@pytest.mark.parametrize("preset", ["d435", "kinect_v2"])
def test_a_step_edge_yields_invalid_pixels_along_it(preset):
    m = dataclasses.replace(PRESETS[preset], lateral_std_px=0.0, shadow_baseline=0.0)
    out = noisy_depth(step(0.6, 0.9, 80), m, frame_rng(1, 0.0), K)
    zero = out == 0
    # Every row has zeros at the edge, none far from it.
    assert zero[:, 79:81].all(axis=1).all()
    assert not zero[:, :70].any() and not zero[:, 90:].any()


def test_projector_shadow_width_follows_the_disparity_lead():
    fx = K[0]
    m = SensorModel(shadow_baseline=0.05)
    d = step(0.6, 0.9, 80)
    valid = np.ones(d.shape, bool)
    shadow = shadow_mask(d.astype(float), valid, fx, m)
    lead = fx * 0.05 * (1 / 0.6 - 1 / 0.9)
    cols = np.nonzero(shadow[0])[0]
    # The background left of the near surface (towards -x_C), about `lead` pixels of it.
    assert cols.max() == 79
    assert len(cols) == pytest.approx(lead, abs=1.0)
    assert (shadow == shadow[0]).all()


def test_dark_surfaces_drop_out():
    m = SensorModel(dark_luminance=0.1, dark_dropout=1.0)
    color = np.full((H, W, 4), 200, np.uint8)
    color[:, :40, :3] = 5
    out = noisy_depth(plane(0.8), m, frame_rng(0, 0.0), K, color)[:, :, 0]
    assert (out[:, :40] == 0).all() and np.allclose(out[:, 40:], 0.8)


def test_grazing_surfaces_drop_out():
    m = SensorModel(grazing_max_deg=60.0)
    fx, fy, cx, cy = K
    # A plane tilted 80 degrees about the camera's y axis, z = 2 + tan(80 deg) x (C), whose
    # incidence angle to the pixel rays varies along the rows.
    t = np.tan(np.radians(80.0))
    v, u = np.mgrid[0:H, 0:W].astype(float)
    z = 2.0 / (1 - t * (u - cx) / fx)
    d = np.where(z > 0, z, np.inf)
    ray = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    n = np.array([-t, 0.0, 1.0]) / np.hypot(t, 1.0)
    angle = np.degrees(np.arccos(np.abs(ray @ n) / np.linalg.norm(ray, axis=-1)))
    out = noisy_depth(d, m, frame_rng(0, 0.0), K)
    seen = np.isfinite(d)
    assert (seen & (angle > 62)).sum() > 100 and (seen & (angle < 58)).sum() > 100
    assert (out[seen & (angle > 62)] == 0).all()
    assert (out[seen & (angle < 58)] > 0).all()
    assert (noisy_depth(plane(0.8), m, frame_rng(0, 0.0), K) > 0).all()


def test_same_seed_same_image_other_seed_other_image():
    m = PRESETS["d435"]
    d = step(0.6, 0.9, 80)
    color = np.full((H, W, 4), 120, np.uint8)
    a = noisy_depth(d, m, frame_rng(7, 0.5), K, color)
    b = noisy_depth(d, m, frame_rng(7, 0.5), K, color)
    c = noisy_depth(d, m, frame_rng(8, 0.5), K, color)
    t = noisy_depth(d, m, frame_rng(7, 0.6), K, color)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, t)
    ca = noisy_color(color, m, frame_rng(7, 0.5))
    assert np.array_equal(ca, noisy_color(color, m, frame_rng(7, 0.5)))
    assert not np.array_equal(ca, noisy_color(color, m, frame_rng(8, 0.5)))


def test_ideal_is_exactly_the_identity():
    m = PRESETS["ideal"]
    assert m.is_ideal and not PRESETS["d435"].is_ideal
    d = step(0.6, 0.9, 80)
    d[0, 0] = np.inf
    color = np.random.default_rng(0).integers(0, 256, (H, W, 4), dtype=np.uint8)
    assert noisy_depth(d, m, frame_rng(0, 0.0), K) is d
    assert noisy_color(color, m, frame_rng(0, 0.0)) is color


def test_color_noise_levels_and_alpha():
    m = SensorModel(full_well_e=1000.0, read_noise_e=0.0)
    color = np.full((H, W, 4), 128, np.uint8)
    color[..., 3] = 77
    out = noisy_color(color, m, frame_rng(0, 0.0))
    assert (out[..., 3] == 77).all()
    # Shot noise: std of the level (0.5 of full scale) is sqrt(500 e) / 1000 e * 255 counts.
    expected = np.sqrt(500.0) / 1000.0 * 255.0
    assert np.std(out[..., :3].astype(float)) == pytest.approx(expected, rel=0.10)
    # Exposure and white-balance gains move the channels' means, by frame.
    g = SensorModel(white_balance_std=0.1, exposure_std=0.1)
    means = [noisy_color(color, g, frame_rng(0, t))[..., :3].mean(axis=(0, 1)) for t in (0, 1)]
    assert not np.allclose(means[0], means[1])
    assert np.ptp(means[0]) > 0  # channels apart within one frame


def test_resolve_noise_overrides_a_preset():
    m = resolve_noise(SensorNoise(preset="kinect_v2", lateral_std_px=0.0))
    assert m.lateral_std_px == 0.0 and m.axial_a == PRESETS["kinect_v2"].axial_a
    assert resolve_noise(SensorNoise()) == SensorModel()
    with pytest.raises(KeyError):
        resolve_noise(SensorNoise(preset="nope"))


def test_noise_level_scales_the_draws_and_keeps_the_geometry():
    d435 = PRESETS["d435"]
    half = resolve_noise(SensorNoise(preset="d435", level=0.5))
    z = np.array([0.6, 1.2])
    assert np.allclose(axial_sigma(z, half), 0.5 * axial_sigma(z, d435))
    assert half.lateral_std_px == 0.25 and half.exposure_std == 0.025
    assert half.dark_dropout == 0.25 and half.full_well_e == 4 * d435.full_well_e
    # Quantization and the invalid-pixel geometry are the sensor's, at every level.
    assert (half.disparity_step_px, half.edge_jump, half.shadow_baseline) == (
        d435.disparity_step_px,
        d435.edge_jump,
        d435.shadow_baseline,
    )
    assert resolve_noise(SensorNoise(preset="d435", level=4.0)).dark_dropout == 1.0
    assert resolve_noise(SensorNoise(preset="d435", level=0.0)).is_ideal
    assert resolve_noise(SensorNoise(preset="d435", level=1.0)) == d435
    # On a flat plane the measured depth noise follows the level.
    stds = []
    for k in (1.0, 2.0):
        out = noisy_depth(
            plane(1.2), resolve_noise(SensorNoise(preset="d435", level=k)), frame_rng(4, 0.0), K
        )[:, :, 0]
        stds.append(float(np.std(out[out > 0])))
    assert stds[1] == pytest.approx(2 * stds[0], rel=0.10)


def test_calibration_offset_is_seeded_and_sized():
    a = calibration_offset(5, 0.003, 0.2)
    assert a.IsExactlyEqualTo(calibration_offset(5, 0.003, 0.2))
    assert not a.IsExactlyEqualTo(calibration_offset(6, 0.003, 0.2))
    assert calibration_offset(5, 0.0, 0.0).IsExactlyIdentity()
    xyz = np.array([calibration_offset(s, 0.003, 0.2).translation() for s in range(400)])
    assert np.std(xyz) == pytest.approx(0.003, rel=0.15)


# ---------------------------------------------------------------------------------------------
# The scenario fields camera.noise and camera.calibration_error.


PILE = """
name: t
target: red
bags:
  - {name: red, color: [0.8, 0.1, 0.1], xyz: [0.6, 0.0, 0.025]}
"""


def _load(text: str, overrides=()):
    """The scenario of a one-bag pile plus `text` (YAML lines: "{}" adds none)."""
    from pile_retrieval.diagrams.scenario_loader import load_scenario_text

    extra = "" if text == "{}" else text
    return load_scenario_text(PILE + extra, "s.yaml", overrides)


def test_scenario_camera_noise_default_is_ideal():
    s = _load("{}")
    assert s.camera.sensor_model().is_ideal
    assert s.camera.calibration_error.xyz_std == 0.0


def test_scenario_camera_noise_by_name_and_by_fields():
    s = _load("camera: {noise: d435, calibration_error: {xyz_std: 0.003, rpy_std_deg: 0.2}}")
    assert s.camera.sensor_model() == PRESETS["d435"]
    assert s.camera.calibration_error.rpy_std_deg == 0.2
    s = _load("camera: {noise: {preset: kinect_v2, lateral_std_px: 0.0}}")
    assert s.camera.sensor_model() == dataclasses.replace(PRESETS["kinect_v2"], lateral_std_px=0.0)
    s = _load("{}", ["camera.noise=kinect_v2"])
    assert s.camera.sensor_model() == PRESETS["kinect_v2"]
    s = _load("camera: {noise: d435}", ["camera.noise.edge_width_px=4"])
    assert s.camera.sensor_model() == dataclasses.replace(PRESETS["d435"], edge_width_px=4)


def test_resolved_scenario_reads_back():
    from pile_retrieval.diagrams.scenario import scenario_yaml

    s = _load("camera: {noise: {preset: d435, edge_width_px: 3}}")
    from pile_retrieval.diagrams.scenario_loader import load_scenario_text

    again = load_scenario_text(scenario_yaml(s), "again.yaml")
    assert again.camera.sensor_model() == s.camera.sensor_model()


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "camera: {noise: realsense}",
            "s.yaml: field 'camera.noise' is 'realsense'; allowed: ideal, d435, kinect_v2",
        ),
        ("camera: {noise: {preset: d435, dark_dropout: 2.0}}", "camera.noise.dark_dropout"),
        ("camera: {noise: {preset: ideal, axial_a: -1.0}}", "camera.noise.axial_a"),
        ("camera: {noise: {preset: ideal, disparity_step_px: 0.1}}", "camera.noise.focal_px"),
        ("camera: {noise: {presets: d435}}", "unknown field 'camera.noise.presets'"),
        ("camera: {noise: 3}", "field 'camera.noise' must be a mapping"),
        ("camera: {noise: {preset: d435, level: 9}}", "'camera.noise.level' must lie in [0, 4]"),
        (
            "camera: {calibration_error: {xyz_std: -0.001}}",
            "camera.calibration_error.xyz_std",
        ),
    ],
)
def test_bad_camera_noise_is_one_line_naming_the_field(text, message):
    from pile_retrieval.diagrams.scenario import ScenarioError

    with pytest.raises(ScenarioError) as e:
        _load(text)
    assert message in str(e.value) and "\n" not in str(e.value)


# ---------------------------------------------------------------------------------------------
# The system.


def _fixed_noise_context(system, depth: np.ndarray, color: np.ndarray, time: float):
    from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

    context = system.CreateDefaultContext()
    context.SetTime(time)
    d = ImageDepth32F(W, H)
    d.mutable_data[:] = depth.reshape(H, W, 1)
    c = ImageRgba8U(W, H)
    c.mutable_data[:] = color
    system.GetInputPort("depth_image").FixValue(context, d)
    system.GetInputPort("color_image").FixValue(context, c)
    return context


def test_rgbd_noise_system_outputs_the_core_s_images():
    from pile_retrieval.diagrams.sensor_model import COLOR, DEPTH, RgbdNoise

    m = PRESETS["d435"]
    system = RgbdNoise(m, seed=11, intrinsics=K)
    depth = step(0.6, 0.9, 80)
    color = np.full((H, W, 4), 90, np.uint8)
    ctx = _fixed_noise_context(system, depth, color, 0.25)
    d = system.GetOutputPort("depth_image").Eval(ctx).data
    c = system.GetOutputPort("color_image").Eval(ctx).data
    want_d = noisy_depth(depth, m, frame_rng(11, 0.25, DEPTH), K, color)
    assert np.array_equal(d[:, :, 0], want_d)
    assert np.array_equal(c, noisy_color(color, m, frame_rng(11, 0.25, COLOR)))
    assert (d == 0).any() and not np.array_equal(c, color)
    # Another time, another frame's draw.
    ctx2 = _fixed_noise_context(system, depth, color, 0.5)
    assert not np.array_equal(system.GetOutputPort("depth_image").Eval(ctx2).data, d)


# ---------------------------------------------------------------------------------------------
# In the station.


def _station(*overrides):
    from pile_retrieval.diagrams.scenario import SCENARIO_DIR
    from pile_retrieval.diagrams.scenario_loader import load_scenario
    from pile_retrieval.diagrams.station import MakeStation

    s = load_scenario(
        SCENARIO_DIR / "single_visible.yaml",
        ["camera.width=160", "camera.height=120", *overrides],
    )
    return MakeStation(s)


def _images(handles):
    from pile_retrieval.models import robot

    d = handles.diagram
    ctx = d.CreateDefaultContext()
    d.GetInputPort("iiwa.position").FixValue(ctx, robot.IIWA_HOME_Q)
    d.GetInputPort("gripper.position").FixValue(ctx, [0.11])
    camera = d.GetSubsystemByName("camera")
    rendered = camera.depth_image_32F_output_port().Eval(d.GetSubsystemContext(camera, ctx))
    out = {
        name: d.GetOutputPort(f"camera.{name}").Eval(ctx)
        for name in ("color_image", "depth_image", "X_WC")
    }
    return np.array(rendered.data), out


def test_ideal_station_has_no_noise_system_and_the_true_pose():
    from pile_retrieval.systems.camera import look_at

    h = _station()
    assert "camera_noise" not in {s.get_name() for s in h.diagram.GetSystems()}
    rendered, out = _images(h)
    cam = h.scenario.camera
    assert out["X_WC"].IsExactlyEqualTo(look_at(cam.position, cam.look_at))
    assert np.array_equal(np.array(out["depth_image"].data), rendered)


def test_noisy_station_reports_the_noise_system_s_images():
    h = _station("camera.noise=d435")
    assert "camera_noise" in {s.get_name() for s in h.diagram.GetSystems()}
    rendered, out = _images(h)
    depth = np.array(out["depth_image"].data)
    seen = np.isfinite(rendered) & (rendered > 0)
    assert (depth[seen] == 0).any()
    assert not np.array_equal(depth, rendered)


def test_calibration_error_moves_only_the_robot_s_pose():
    from pile_retrieval.diagrams.sensor_model import calibration_offset

    true_h = _station()
    h = _station("camera.calibration_error={xyz_std: 0.003, rpy_std_deg: 0.3}")
    rendered_true, out_true = _images(true_h)
    rendered, out = _images(h)
    assert np.array_equal(rendered, rendered_true)
    assert np.array_equal(np.array(out["depth_image"].data), rendered_true)
    X_CC = calibration_offset(h.scenario.seed, 0.003, 0.3)
    assert not X_CC.IsNearlyEqualTo(calibration_offset(0, 0.0, 0.0), 1e-4)
    assert out["X_WC"].IsNearlyEqualTo(out_true["X_WC"] @ X_CC, 1e-12)
    assert h.X_WC.IsExactlyEqualTo(true_h.X_WC)
