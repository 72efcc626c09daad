"""The RGB-D camera's hardware: what a real sensor does to the images the renderer draws.

A SensorModel holds the figures of one camera; `noisy_depth` and `noisy_color` apply them to
one rendered frame (plain numpy, vectorised, every draw from the generator passed in). The
presets are "ideal" (the identity: today's rendered images), "d435" and "kinect_v2"; a
scenario picks one by name and may override single fields (SensorNoise).

Depth (H, W) is metres along the optical axis, as Drake's RgbdSensor renders it (0 closer than
the depth range, inf beyond it); invalid pixels come out as 0. Color is (H, W, 3 or 4) uint8;
an alpha channel passes through unchanged.

Frames: C camera (Drake's convention: +z optical axis, +x right, +y down). The stereo baseline
and the projector offset run along +x_C. Pixel (u, v) = (column, row).
"""

import dataclasses
from dataclasses import dataclass
from typing import cast

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageDepth32F, ImageRgba8U

from pile_retrieval.systems.lifetime import weak

__all__ = [
    "SensorModel",
    "SensorNoise",
    "CalibrationError",
    "PRESETS",
    "expand_noise_name",
    "check_noise",
    "resolve_noise",
    "scaled_model",
    "axial_sigma",
    "quantize_disparity",
    "discontinuity_mask",
    "shadow_mask",
    "grazing_mask",
    "lateral_jitter",
    "noisy_depth",
    "noisy_color",
    "frame_rng",
    "calibration_offset",
    "RgbdNoise",
]


@dataclass(frozen=True)
class SensorModel:
    """The figures of one RGB-D camera; every default is "off" (the ideal camera)."""

    # Axial depth noise, one standard deviation, metres, as a function of depth z:
    #   sigma_z = axial_a + axial_b (z - axial_z0)^2 + z^2 stereo_subpixel / (focal_px baseline)
    # The first two terms are the empirical model of Nguyen et al. 2012; the last is the RMS
    # error of a stereo matcher with sub-pixel accuracy stereo_subpixel (Intel, "Tuning depth
    # cameras for best performance", Grunnet-Jepsen et al.).
    axial_a: float = 0.0
    axial_b: float = 0.0
    axial_z0: float = 0.0
    stereo_subpixel: float = 0.0
    # Focal length of the depth imager in its own pixels and the stereo (or projector-camera)
    # baseline, metres: they set the disparity d = focal_px baseline / z.
    focal_px: float = 0.0
    baseline: float = 0.0
    # Disparity quantization step, pixels (0: off); needs focal_px and baseline.
    disparity_step_px: float = 0.0
    # Depth output quantization step, metres (0: off): the sensor's depth unit.
    depth_step: float = 0.0
    # Lateral noise, one standard deviation in image pixels: each pixel reports the depth of a
    # neighbour this far off, which jags the edges (flat surfaces keep their depth).
    lateral_std_px: float = 0.0
    # Depth discontinuities: a pixel whose 4-neighbour differs by more than edge_jump times its
    # depth is invalid, and so is every pixel within edge_width_px of it (0: off).
    edge_jump: float = 0.0
    edge_width_px: int = 0
    # Projector (or second imager) offset along +x_C, metres: the background beside a nearer
    # surface that it cannot see is invalid (0: off).
    shadow_baseline: float = 0.0
    # Surfaces seen at more than this angle from their normal return nothing, degrees (90: off).
    grazing_max_deg: float = 90.0
    # Dark surfaces: pixels whose color luminance (0..1) is below dark_luminance drop out with
    # probability dark_dropout.
    dark_luminance: float = 0.0
    dark_dropout: float = 0.0
    # Color: electrons at full scale (shot noise; 0: off) and read noise, electrons (EMVA 1288
    # linear camera model), and per-frame log-normal white-balance (per channel) and exposure
    # gains, standard deviations of the log gain.
    full_well_e: float = 0.0
    read_noise_e: float = 0.0
    white_balance_std: float = 0.0
    exposure_std: float = 0.0

    @property
    def is_ideal(self) -> bool:
        return self == SensorModel()


PRESETS = {
    "ideal": SensorModel(),
    # Intel RealSense D435 at 848 x 480 depth: baseline 50 mm and 87 deg horizontal field of
    # view (Intel RealSense D400 Series datasheet), so focal_px = 424 / tan(43.5 deg) = 447;
    # sub-pixel RMS 0.08 (the typical figure of Intel's depth-camera tuning whitepaper,
    # Grunnet-Jepsen et al.; 0.05..0.1), depth unit 1 mm (the SDK's default). Taken as
    # estimates, not from a datasheet: disparity steps of 1/32 pixel, the lateral, edge,
    # grazing and dark-surface figures, and the color sensor's (full well, read noise, gain
    # jitter: typical of a small-pixel CMOS color sensor). The left imager is the reference,
    # so the right one's occlusion shadows the background beside near surfaces.
    "d435": SensorModel(
        stereo_subpixel=0.08,
        focal_px=447.0,
        baseline=0.050,
        disparity_step_px=1.0 / 32.0,
        depth_step=0.001,
        lateral_std_px=0.5,
        edge_jump=0.03,
        edge_width_px=1,
        shadow_baseline=0.050,
        grazing_max_deg=75.0,
        dark_luminance=0.05,
        dark_dropout=0.5,
        full_well_e=6000.0,
        read_noise_e=5.0,
        white_balance_std=0.03,
        exposure_std=0.05,
    ),
    # Kinect: axial sigma_z = 0.0012 + 0.0019 (z - 0.4)^2 m and lateral sigma 0.8 px (Nguyen,
    # Izadi, Lovell, "Modeling Kinect sensor noise for improved 3D reconstruction and
    # tracking", 3DIMPVT 2012, measured on the structured-light Kinect; its figures stand in
    # for the time-of-flight Kinect v2's), depth unit 1 mm (the v2's 16-bit millimetre depth).
    # Time of flight has no disparity to quantize; it returns flying pixels along depth
    # discontinuities (dropped as invalid) and nothing at grazing angles; the IR emitter sits
    # beside the sensor: a short shadow. Taken as estimates: the edge, shadow, grazing,
    # dark-surface and color figures.
    "kinect_v2": SensorModel(
        axial_a=0.0012,
        axial_b=0.0019,
        axial_z0=0.4,
        depth_step=0.001,
        lateral_std_px=0.8,
        edge_jump=0.02,
        edge_width_px=2,
        shadow_baseline=0.02,
        grazing_max_deg=70.0,
        dark_luminance=0.03,
        dark_dropout=0.3,
        full_well_e=10000.0,
        read_noise_e=8.0,
        white_balance_std=0.03,
        exposure_std=0.05,
    ),
}


@dataclass
class SensorNoise:
    """camera.noise of a scenario: a preset by name, any of its figures overridden (None keeps
    the preset's); the fields are SensorModel's."""

    preset: str = "ideal"
    # The noise level relative to the figures below, for studies of how a result degrades
    # with noise (scaled_model): 1 is the camera as given, 0 the ideal one, 2 twice as noisy.
    level: float = 1.0
    axial_a: float | None = None
    axial_b: float | None = None
    axial_z0: float | None = None
    stereo_subpixel: float | None = None
    focal_px: float | None = None
    baseline: float | None = None
    disparity_step_px: float | None = None
    depth_step: float | None = None
    lateral_std_px: float | None = None
    edge_jump: float | None = None
    edge_width_px: int | None = None
    shadow_baseline: float | None = None
    grazing_max_deg: float | None = None
    dark_luminance: float | None = None
    dark_dropout: float | None = None
    full_well_e: float | None = None
    read_noise_e: float | None = None
    white_balance_std: float | None = None
    exposure_std: float | None = None


@dataclass
class CalibrationError:
    """camera.calibration_error of a scenario: standard deviations of the drawn error between
    the true camera pose (which renders) and the one the robot's systems use."""

    # Per axis of C, metres (a few millimetres for a hand-eye calibration).
    xyz_std: float = 0.0
    # Per roll, pitch and yaw about C's axes, degrees (a few tenths).
    rpy_std_deg: float = 0.0


def expand_noise_name(raw):
    """The raw camera.noise value as a mapping: a preset's name becomes {"preset": name}; any
    other value is returned as it is (the schema check names what is wrong with it)."""
    return {"preset": raw} if isinstance(raw, str) else raw


# camera.noise.level's upper bound: beyond it most depth pixels of a pile drop out.
MAX_LEVEL = 4.0
# The SensorModel fields that are standard deviations of a draw: scaled_model multiplies them.
_STDS = (
    "axial_a",
    "axial_b",
    "stereo_subpixel",
    "lateral_std_px",
    "read_noise_e",
    "white_balance_std",
    "exposure_std",
)

# Fields that are fractions (0..1) rather than any number >= 0.
_FRACTIONS = ("dark_luminance", "dark_dropout")


def check_noise(n: SensorNoise, where: str = "camera.noise") -> str | None:
    """The first problem of a SensorNoise as one line naming its field and the allowed values,
    or None."""
    if not (np.isfinite(n.level) and 0 <= n.level <= MAX_LEVEL):
        return f"field '{where}.level' must lie in [0, {MAX_LEVEL:g}], got {n.level}"
    if n.preset not in PRESETS:
        return (
            f"field '{where}' is {n.preset!r}; allowed: {', '.join(PRESETS)}, or a mapping "
            f"of a preset and the fields it overrides"
        )
    m = resolve_noise(n)
    for f in dataclasses.fields(m):
        value = getattr(m, f.name)
        if not np.isfinite(value) or value < 0:
            return f"field '{where}.{f.name}' must be a number >= 0, got {value}"
        if f.name in _FRACTIONS and value > 1:
            return f"field '{where}.{f.name}' must lie in [0, 1], got {value}"
    if not 0 < m.grazing_max_deg <= 90:
        g = m.grazing_max_deg
        return f"field '{where}.grazing_max_deg' must lie in (0, 90] degrees, got {g}"
    if (m.stereo_subpixel > 0 or m.disparity_step_px > 0) and not (
        m.focal_px > 0 and m.baseline > 0
    ):
        return (
            f"fields '{where}.stereo_subpixel' and '{where}.disparity_step_px' need "
            f"'{where}.focal_px' and '{where}.baseline' > 0, got {m.focal_px} and {m.baseline}"
        )
    return None


def scaled_model(m: SensorModel, level: float) -> SensorModel:
    """m at `level` times its noise: every standard deviation (_STDS) times level, the dark
    dropout probability times level (at most 1) and shot noise's standard deviation times
    level (full well / level^2). What is not drawn stays: quantization, and the geometry of
    invalid pixels (depth discontinuities, the projector's shadow, grazing surfaces), which
    is the sensor's and not a noise level's. Level 0 is the ideal camera, level 1 is m."""
    if level == 0:
        return SensorModel()
    if level == 1:
        return m
    changes = {name: getattr(m, name) * level for name in _STDS}
    changes["dark_dropout"] = min(1.0, m.dark_dropout * level)
    changes["full_well_e"] = m.full_well_e / level**2
    return dataclasses.replace(m, **changes)


def resolve_noise(n: SensorNoise) -> SensorModel:
    """The SensorModel of a SensorNoise: its preset with the fields it sets replaced, at its
    level (scaled_model); raises KeyError for an unknown preset."""
    base = PRESETS[n.preset]
    overrides = {
        f.name: getattr(n, f.name)
        for f in dataclasses.fields(n)
        if f.name not in ("preset", "level") and getattr(n, f.name) is not None
    }
    return scaled_model(dataclasses.replace(base, **overrides), n.level)


# ---------------------------------------------------------------------------------------------
# Depth.


def axial_sigma(z: np.ndarray, m: SensorModel) -> np.ndarray:
    """Axial standard deviation (metres) at depth z (metres), see SensorModel.axial_a."""
    z = np.asarray(z, dtype=np.float64)
    sigma = m.axial_a + m.axial_b * (z - m.axial_z0) ** 2
    if m.stereo_subpixel > 0:
        sigma = sigma + z**2 * m.stereo_subpixel / (m.focal_px * m.baseline)
    return sigma


def quantize_disparity(z: np.ndarray, m: SensorModel) -> np.ndarray:
    """Depth z (metres, > 0) rounded to the nearest disparity level of m, then to its depth
    unit; unchanged where those steps are 0."""
    z = np.asarray(z, dtype=np.float64)
    if m.disparity_step_px > 0:
        fb = m.focal_px * m.baseline
        d = np.maximum(np.round(fb / z / m.disparity_step_px), 1.0) * m.disparity_step_px
        z = fb / d
    if m.depth_step > 0:
        z = np.round(z / m.depth_step) * m.depth_step
    return z


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """mask grown by `radius` pixels (a square neighbourhood)."""
    out = mask.copy()
    for axis in (0, 1):
        grown = out.copy()
        for s in range(1, radius + 1):
            grown |= np.roll(out, s, axis=axis) | np.roll(out, -s, axis=axis)
        out = grown
    return out


def discontinuity_mask(z: np.ndarray, valid: np.ndarray, m: SensorModel) -> np.ndarray:
    """True at pixels beside a depth jump of more than m.edge_jump times their depth (or beside
    an invalid pixel), grown by m.edge_width_px."""
    if m.edge_jump <= 0:
        return np.zeros(z.shape, bool)
    zz = np.where(valid, z, 0.0)
    jump = np.zeros(z.shape, bool)
    for axis in (0, 1):
        diff = np.abs(np.diff(zz, axis=axis))
        near = np.minimum(
            np.delete(zz, -1, axis=axis), np.delete(zz, 0, axis=axis)
        )  # the nearer of each pair; 0 where one is invalid
        big = diff > m.edge_jump * np.maximum(near, 1e-9)
        big &= np.delete(valid, -1, axis=axis) | np.delete(valid, 0, axis=axis)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        jump |= np.pad(big, pad)
        pad[axis] = (1, 0)
        jump |= np.pad(big, pad)
    return _dilate(jump, m.edge_width_px) & valid


def shadow_mask(z: np.ndarray, valid: np.ndarray, fx: float, m: SensorModel) -> np.ndarray:
    """True at background pixels that the projector (offset m.shadow_baseline along +x_C) does
    not see past a nearer surface: pixel u at depth z_b lies in the shadow of pixel u + s at
    depth z_n when fx b (1 / z_n - 1 / z_b) rounds to s (both map to one projector pixel);
    fx is the rendered image's focal length, pixels."""
    if m.shadow_baseline <= 0:
        return np.zeros(z.shape, bool)
    inv = np.where(valid, 1.0 / np.where(valid, z, 1.0), 0.0)
    lead = fx * m.shadow_baseline
    max_shift = int(np.ceil(lead * (inv.max() - inv[valid].min()))) if valid.any() else 0
    shadow = np.zeros(z.shape, bool)
    width = z.shape[1]
    for s in range(1, min(max_shift, width - 1) + 1):
        # Compare pixel u with u + s (the occluder lies towards +x_C of its shadow).
        gap = lead * (inv[:, s:] - inv[:, :-s])
        shadow[:, :-s] |= (np.abs(gap - s) <= 0.5) & valid[:, s:]
    return shadow & valid


def grazing_mask(z: np.ndarray, valid: np.ndarray, intrinsics, m: SensorModel) -> np.ndarray:
    """True where the surface normal (from the depth image's gradients) lies more than
    m.grazing_max_deg from the viewing ray."""
    if m.grazing_max_deg >= 90.0:
        return np.zeros(z.shape, bool)
    fx, fy, cx, cy = intrinsics
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    zz = np.where(valid, z, 0.0)
    p = np.stack([(u - cx) * zz / fx, (v - cy) * zz / fy, zz], axis=-1)
    du = np.gradient(p, axis=1)
    dv = np.gradient(p, axis=0)
    n = np.cross(du, dv)
    ray = p / np.maximum(np.linalg.norm(p, axis=-1, keepdims=True), 1e-12)
    cos = np.abs(np.sum(n * ray, axis=-1)) / np.maximum(np.linalg.norm(n, axis=-1), 1e-12)
    return valid & (cos < np.cos(np.radians(m.grazing_max_deg)))


def lateral_jitter(
    z: np.ndarray, valid: np.ndarray, m: SensorModel, rng: np.random.Generator
) -> tuple:
    """(depth, valid) with each pixel taking those of a neighbour offset by rounded Gaussian
    (du, dv) of std m.lateral_std_px (clamped to the image)."""
    if m.lateral_std_px <= 0:
        return z, valid
    h, w = z.shape
    v, u = np.mgrid[0:h, 0:w]
    dv, du = np.rint(rng.normal(0.0, m.lateral_std_px, size=(2, h, w))).astype(int)
    vv = np.clip(v + dv, 0, h - 1)
    uu = np.clip(u + du, 0, w - 1)
    return z[vv, uu], valid[vv, uu]


def _luminance(color: np.ndarray) -> np.ndarray:
    """Rec. 709 luminance in [0, 1] of an (H, W, 3+) uint8 image."""
    rgb = np.asarray(color[..., :3], dtype=np.float64) / 255.0
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def noisy_depth(
    depth: np.ndarray,
    m: SensorModel,
    rng: np.random.Generator,
    intrinsics,
    color: np.ndarray | None = None,
) -> np.ndarray:
    """The depth image (H, W) or (H, W, 1) a camera with figures m reports of the rendered
    `depth` (same shape, float32): lateral jitter, invalid pixels (discontinuities, shadow,
    grazing, dark surfaces of `color`), axial Gaussian noise, quantization; invalid -> 0.
    intrinsics: (fx, fy, cx, cy) of the rendered image. The ideal model returns `depth`."""
    if m.is_ideal:
        return depth
    d = np.asarray(depth, dtype=np.float64)
    shape = d.shape
    if d.ndim == 3:
        d = d[:, :, 0]
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(d) & (d > 0)
    z, valid = lateral_jitter(d, valid, m, rng)
    drop = discontinuity_mask(z, valid, m)
    drop |= shadow_mask(z, valid, intrinsics[0], m)
    drop |= grazing_mask(z, valid, intrinsics, m)
    if color is not None and m.dark_dropout > 0:
        dark = _luminance(color) < m.dark_luminance
        drop |= dark & (rng.random(z.shape) < m.dark_dropout)
    zs = np.where(valid, z, 1.0)
    noisy = zs + rng.normal(size=z.shape) * axial_sigma(zs, m)
    noisy = quantize_disparity(np.maximum(noisy, 1e-6), m)
    keep = valid & ~drop
    out = np.where(keep, noisy, np.where(np.isinf(z), z, 0.0))
    return out.astype(np.float32).reshape(shape)


# ---------------------------------------------------------------------------------------------
# Color.


def noisy_color(color: np.ndarray, m: SensorModel, rng: np.random.Generator) -> np.ndarray:
    """The color image (H, W, 3 or 4) uint8 a camera with figures m reports of the rendered
    `color`: per-frame exposure and per-channel white-balance gains, then shot noise (Poisson
    in electrons, drawn as its Gaussian limit) and read noise; alpha unchanged. The ideal model
    returns `color`."""
    if m.is_ideal:
        return color
    c = np.asarray(color)
    rgb = c[..., :3].astype(np.float64) / 255.0
    gain = np.exp(rng.normal(0.0, m.exposure_std)) * np.exp(
        rng.normal(0.0, m.white_balance_std, size=3)
    )
    rgb = rgb * gain
    if m.full_well_e > 0:
        e = rgb * m.full_well_e
        e = e + rng.normal(size=e.shape) * np.sqrt(np.maximum(e, 0.0) + m.read_noise_e**2)
        rgb = e / m.full_well_e
    out = c.copy()
    out[..., :3] = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    return out


# ---------------------------------------------------------------------------------------------
# Seeds and calibration.

# Stream ids that keep the per-frame draws and the calibration draw apart for one seed.
_FRAME_STREAM = 1
_CALIBRATION_STREAM = 2
# Channels of one frame's draws.
DEPTH, COLOR = 0, 1


def frame_rng(seed: int, time: float, channel: int = DEPTH) -> np.random.Generator:
    """The generator of the frame rendered at `time` (s) in the trial seeded `seed`, for one
    channel (DEPTH or COLOR): the same seed and time draw the same noise."""
    t_us = int(round(float(time) * 1e6))
    return np.random.default_rng([int(seed), _FRAME_STREAM, t_us, int(channel)])


def calibration_offset(seed: int, xyz_std: float, rpy_std_deg: float) -> RigidTransform:
    """X_CC' of the trial seeded `seed`: the camera pose the robot's systems believe is
    X_WC' = X_WC X_CC', a Gaussian translation (std xyz_std, metres, per axis) and roll, pitch,
    yaw (std rpy_std_deg, degrees, each) in C."""
    rng = np.random.default_rng([int(seed), _CALIBRATION_STREAM])
    xyz = rng.normal(0.0, xyz_std, size=3)
    rpy = np.radians(rng.normal(0.0, rpy_std_deg, size=3))
    return RigidTransform(RollPitchYaw(rpy), xyz)


# ---------------------------------------------------------------------------------------------
# The system.


class RgbdNoise(LeafSystem):
    """The camera hardware between an RgbdSensor's rendered images and their readers.

    Input ports: color_image (ImageRgba8U), depth_image (ImageDepth32F), as rendered.
    Output ports: color_image, depth_image, as the camera with figures `model` reports them;
    the draws of a frame come from frame_rng(seed, time of the evaluation).
    intrinsics: (fx, fy, cx, cy) of the rendered images."""

    def __init__(self, model: SensorModel, seed: int, intrinsics):
        super().__init__()
        self._model = model
        self._seed = int(seed)
        self._K = tuple(float(k) for k in intrinsics)
        self._color_in = self.DeclareAbstractInputPort(
            name="color_image", model_value=AbstractValue.Make(ImageRgba8U())
        )
        self._depth_in = self.DeclareAbstractInputPort(
            name="depth_image", model_value=AbstractValue.Make(ImageDepth32F())
        )
        self.DeclareAbstractOutputPort(
            name="color_image",
            alloc=lambda: AbstractValue.Make(ImageRgba8U()),
            calc=weak(self._calc_color),
        )
        self.DeclareAbstractOutputPort(
            name="depth_image",
            alloc=lambda: AbstractValue.Make(ImageDepth32F()),
            calc=weak(self._calc_depth),
        )

    def _calc_color(self, context, output) -> None:
        image = cast(ImageRgba8U, self._color_in.Eval(context))
        rng = frame_rng(self._seed, context.get_time(), COLOR)
        out = ImageRgba8U(image.width(), image.height())
        np.asarray(out.mutable_data)[:] = noisy_color(np.asarray(image.data), self._model, rng)
        output.set_value(out)

    def _calc_depth(self, context, output) -> None:
        image = cast(ImageDepth32F, self._depth_in.Eval(context))
        color = (
            np.asarray(cast(ImageRgba8U, self._color_in.Eval(context)).data)
            if self._model.dark_dropout > 0
            else None
        )
        rng = frame_rng(self._seed, context.get_time(), DEPTH)
        out = ImageDepth32F(image.width(), image.height())
        np.asarray(out.mutable_data)[:] = noisy_depth(
            np.asarray(image.data), self._model, rng, self._K, color
        )
        output.set_value(out)
