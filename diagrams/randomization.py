"""Per-trial randomization of the world (scenario `randomization:`): what the simulator draws for
one trial from the ranges a scenario gives, before it builds the station.

Physics: the Coulomb friction of the bags, of the table (with the drop bin and the walls, which
share it) and of the gripper's pads; a scale of every bag's mass; scales of the bags' hinge
stiffness and damping (lumped bags, the out-of-plane and the in-plane hinges alike). Light: the
RenderEngineVtk lights of the camera's renderer (directions, intensities, color temperature).

Every field is a range [lo, hi] drawn uniformly, or absent (null): not drawn, the world keeps
today's value; with nothing given the station is built exactly as without this module. A
friction coefficient is drawn once per surface and set as both the static and the dynamic
coefficient (as the unrandomized world has them), so dynamic <= static holds.

Each field draws from its own generator, numpy.random.default_rng([seed, RANDOMIZATION_STREAM,
tag]) with the trial's seed and a tag fixed by the field's name (CRC-32), and light k adds k:
the same seed draws the same world, and adding a field or a light leaves the others' draws as
they were.

Frames: W world (x forward, z up); a light's direction is given by the azimuth (from +x_W
towards +y_W) and the elevation (above the table plane) of where it comes from.
"""

import dataclasses
import math
import zlib
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import LightParameter, RenderEngineVtkParams, Rgba

from pile_retrieval.systems.checks import ConfigError

# Stream id of these draws, apart from the sensor model's (diagrams/sensor_model.py: 1, 2).
RANDOMIZATION_STREAM = 3
# Color temperatures a light may have, K.
TEMPERATURE_RANGE_K = (1500.0, 15000.0)
# Number of lights a scenario may draw.
MAX_LIGHTS = 8

PHYSICS_FIELDS = (
    "bag_friction",
    "table_friction",
    "pad_friction",
    "bag_mass_scale",
    "hinge_stiffness_scale",
    "hinge_damping_scale",
)
LIGHT_FIELDS = ("azimuth_deg", "elevation_deg", "intensity", "color_temperature_k")


@dataclass
class LightRandomization:
    # Number of lights, each drawn on its own.
    count: int = 1
    # Where each light comes from, degrees: azimuth from +x_W towards +y_W, elevation above
    # the table plane, in (0, 90]; a directional light in W. Both absent: the renderer's
    # headlight (a directional light along the camera's optical axis, as without lights).
    azimuth_deg: list[float] | None = None
    elevation_deg: list[float] | None = None
    # Intensity of each light (absent: 1, the renderer's default).
    intensity: list[float] | None = None
    # Color temperature of each light, K, in [1500, 15000] (absent: white).
    color_temperature_k: list[float] | None = None


@dataclass
class RandomizationConfig:
    # Coulomb friction of the bag fabric (station.bag.friction, station.fem_bag.friction).
    bag_friction: list[float] | None = None
    # Coulomb friction of the table (and of the drop bin and the walls, which share it).
    table_friction: list[float] | None = None
    # Coulomb friction of the gripper's pads (station.gripper.friction).
    pad_friction: list[float] | None = None
    # Factor on every bag's mass (one factor per trial), > 0.
    bag_mass_scale: list[float] | None = None
    # Factors on the hinges' stiffness and damping (lumped bags: station.bag's hinge_* and
    # in_plane_*), > 0.
    hinge_stiffness_scale: list[float] | None = None
    hinge_damping_scale: list[float] | None = None
    # The camera renderer's lights; absent: Drake's default (one headlight).
    light: LightRandomization | None = None


@dataclass
class LightDraw:
    """One drawn light: where it comes from (None: the camera's headlight), its intensity, its
    color temperature (None: white) and the linear RGB it renders with."""

    azimuth_deg: float | None
    elevation_deg: float | None
    intensity: float
    color_temperature_k: float | None
    rgb: list[float]


@dataclass
class Draw:
    """A trial's draw: plain floats, None where the config draws nothing (today's value)."""

    bag_friction: float | None = None
    table_friction: float | None = None
    pad_friction: float | None = None
    bag_mass_scale: float | None = None
    hinge_stiffness_scale: float | None = None
    hinge_damping_scale: float | None = None
    lights: list[LightDraw] | None = None

    @property
    def is_empty(self) -> bool:
        return all(getattr(self, f.name) is None for f in dataclasses.fields(self))

    def to_dict(self) -> dict:
        """JSON-ready (episode.json's "randomization")."""
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------------
# Checks.


def _check_range(value, where: str, low: float, high: float, low_open: bool = False) -> None:
    """A range [lo, hi] with low <= lo <= hi <= high (low < lo with low_open)."""
    if value is None:
        return
    lo_text = f"{low:g} < lo" if low_open else f"{low:g} <= lo"
    hi_text = "" if math.isinf(high) else f" <= {high:g}"
    allowed = f"[lo, hi] with {lo_text} <= hi{hi_text}"
    ok = len(value) == 2 and all(math.isfinite(v) for v in value)
    if ok:
        lo, hi = value
        ok = (lo > low if low_open else lo >= low) and lo <= hi <= high
    if not ok:
        raise ConfigError(where, f"is {list(value)!r}; allowed: {allowed}")


def check_randomization(c: RandomizationConfig) -> None:
    """Raises ConfigError naming the first bad field (relative to RandomizationConfig)."""
    for name in ("bag_friction", "table_friction", "pad_friction"):
        _check_range(getattr(c, name), name, 0.0, math.inf)
    for name in ("bag_mass_scale", "hinge_stiffness_scale", "hinge_damping_scale"):
        _check_range(getattr(c, name), name, 0.0, math.inf, low_open=True)
    light = c.light
    if light is None:
        return
    if not 1 <= light.count <= MAX_LIGHTS:
        raise ConfigError(
            "light.count", f"is {light.count!r}; allowed: an integer in 1 .. {MAX_LIGHTS}"
        )
    if (light.azimuth_deg is None) != (light.elevation_deg is None):
        given, missing = (
            ("azimuth_deg", "elevation_deg")
            if light.elevation_deg is None
            else ("elevation_deg", "azimuth_deg")
        )
        raise ConfigError(
            f"light.{given}",
            f"is given without light.{missing}; allowed: both, or neither (the camera's headlight)",
        )
    _check_range(light.azimuth_deg, "light.azimuth_deg", -360.0, 360.0)
    _check_range(light.elevation_deg, "light.elevation_deg", 0.0, 90.0, low_open=True)
    _check_range(light.intensity, "light.intensity", 0.0, math.inf)
    _check_range(light.color_temperature_k, "light.color_temperature_k", *TEMPERATURE_RANGE_K)


# ---------------------------------------------------------------------------------------------
# Drawing.


def field_rng(seed: int, name: str, *more: int) -> np.random.Generator:
    """The generator of field `name` (and light k: more = (k,)) in the trial seeded `seed`."""
    tag = zlib.crc32(name.encode())
    return np.random.default_rng([int(seed), RANDOMIZATION_STREAM, tag, *map(int, more)])


def _uniform(value, seed: int, name: str, *more: int) -> float | None:
    if value is None:
        return None
    lo, hi = value
    return float(field_rng(seed, name, *more).uniform(lo, hi))


def draw(config: RandomizationConfig | None, seed: int) -> Draw:
    """The trial's draw of `config` (None: nothing drawn) for the trial seeded `seed`."""
    if config is None:
        return Draw()
    out = Draw()
    for name in PHYSICS_FIELDS:
        setattr(out, name, _uniform(getattr(config, name), seed, name))
    light = config.light
    if light is not None:
        out.lights = []
        for k in range(light.count):
            values = {
                name: _uniform(getattr(light, name), seed, f"light.{name}", k)
                for name in LIGHT_FIELDS
            }
            t = values["color_temperature_k"]
            out.lights.append(
                LightDraw(
                    azimuth_deg=values["azimuth_deg"],
                    elevation_deg=values["elevation_deg"],
                    intensity=1.0 if values["intensity"] is None else values["intensity"],
                    color_temperature_k=t,
                    rgb=[1.0, 1.0, 1.0] if t is None else [float(v) for v in blackbody_rgb(t)],
                )
            )
    return out


# ---------------------------------------------------------------------------------------------
# Color temperature -> RGB.
#
# The color of a black body at temperature T: Planck's law of spectral radiance,
#   B(lambda, T) = 2 h c^2 / lambda^5 / (exp(h c / (lambda k T)) - 1),
# weighted by the CIE 1931 2-degree color matching functions over 380-780 nm gives CIE XYZ;
# the matrix of IEC 61966-2-1 (sRGB, D65 white) turns XYZ into linear sRGB; negative
# components (out of gamut, below ~2000 K blue) are clipped to 0 and the largest is scaled
# to 1 (the intensity is set apart). The matching functions are the multi-lobe Gaussian fits
# of C. Wyman, P.-P. Sloan, P. Shirley, "Simple Analytic Approximations to the CIE XYZ Color
# Matching Functions", Journal of Computer Graphics Techniques 2(2), 2013 (their Eq. 2).

_H, _C, _K = 6.62607015e-34, 2.99792458e8, 1.380649e-23  # Planck, light speed, Boltzmann (SI)
_XYZ_TO_SRGB = np.array(
    [
        [3.2406, -1.5372, -0.4986],
        [-0.9689, 1.8758, 0.0415],
        [0.0557, -0.2040, 1.0570],
    ]
)


def _lobe(lam: np.ndarray, mu: float, s_lo: float, s_hi: float) -> np.ndarray:
    """A Gaussian of peak 1 at mu (nm), width s_lo below it and s_hi above it."""
    s = np.where(lam < mu, s_lo, s_hi)
    return np.exp(-0.5 * ((lam - mu) / s) ** 2)


def cie_xyz_matching(lam_nm: np.ndarray) -> np.ndarray:
    """(N, 3) x-bar, y-bar, z-bar at wavelengths lam_nm (Wyman, Sloan, Shirley 2013)."""
    lam = np.asarray(lam_nm, float)
    x = (
        1.056 * _lobe(lam, 599.8, 37.9, 31.0)
        + 0.362 * _lobe(lam, 442.0, 16.0, 26.7)
        - 0.065 * _lobe(lam, 501.1, 20.4, 26.2)
    )
    y = 0.821 * _lobe(lam, 568.8, 46.9, 40.5) + 0.286 * _lobe(lam, 530.9, 16.3, 31.1)
    z = 1.217 * _lobe(lam, 437.0, 11.8, 36.0) + 0.681 * _lobe(lam, 459.0, 26.0, 13.8)
    return np.stack([x, y, z], axis=-1)


def blackbody_rgb(temperature_k: float) -> np.ndarray:
    """Linear sRGB of a black body at temperature_k (K), its largest component 1."""
    lam_nm = np.arange(380.0, 781.0, 1.0)
    lam = lam_nm * 1e-9
    radiance = 1.0 / (lam**5 * np.expm1(_H * _C / (lam * _K * float(temperature_k))))
    xyz = radiance @ cie_xyz_matching(lam_nm)
    rgb = np.clip(_XYZ_TO_SRGB @ xyz, 0.0, None)
    return rgb / rgb.max()


# ---------------------------------------------------------------------------------------------
# Applying a draw.


def light_direction_W(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The unit direction (in W) a light coming from azimuth/elevation (degrees) shines in."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def light_parameter(d: LightDraw) -> LightParameter:
    """The RenderEngineVtk light of a drawn light: directional, in W where it has a direction,
    else the camera's headlight (LightParameter's default frame and direction)."""
    r, g, b = (float(v) for v in d.rgb)
    light = LightParameter(color=Rgba(r, g, b, 1.0), intensity=float(d.intensity))
    if d.azimuth_deg is not None and d.elevation_deg is not None:
        light.frame = "world"
        light.direction = light_direction_W(d.azimuth_deg, d.elevation_deg)
    return light


def render_engine_params(d: Draw) -> RenderEngineVtkParams:
    """The camera renderer's parameters: Drake's default without drawn lights."""
    if d.lights is None:
        return RenderEngineVtkParams()
    return RenderEngineVtkParams(lights=[light_parameter(k) for k in d.lights])


def _scaled(value: float, scale: float | None) -> float:
    return value if scale is None else value * scale


def _value(default: float, drawn: float | None) -> float:
    return default if drawn is None else drawn


def drawn_station(station, d: Draw):
    """The StationConfig (diagrams/station.py) as the simulator builds the trial: bag and pad
    friction and hinge stiffness and damping of the draw; the same object without a draw."""
    if d.is_empty:
        return station
    s, h = d.hinge_stiffness_scale, d.hinge_damping_scale
    bag = dataclasses.replace(
        station.bag,
        friction=_value(station.bag.friction, d.bag_friction),
        hinge_stiffness=_scaled(station.bag.hinge_stiffness, s),
        hinge_damping=_scaled(station.bag.hinge_damping, h),
        in_plane_stiffness=_scaled(station.bag.in_plane_stiffness, s),
        in_plane_damping=_scaled(station.bag.in_plane_damping, h),
    )
    fem_bag = dataclasses.replace(
        station.fem_bag, friction=_value(station.fem_bag.friction, d.bag_friction)
    )
    gripper = dataclasses.replace(
        station.gripper, friction=_value(station.gripper.friction, d.pad_friction)
    )
    return dataclasses.replace(station, bag=bag, fem_bag=fem_bag, gripper=gripper)


def drawn_bags(bags: list, d: Draw) -> list:
    """The scenario's BagSpecs with the drawn mass scale applied; the same list without one."""
    if d.bag_mass_scale is None:
        return bags
    return [dataclasses.replace(b, mass=b.mass * d.bag_mass_scale) for b in bags]


__all__ = [
    "RandomizationConfig",
    "LightRandomization",
    "Draw",
    "LightDraw",
    "check_randomization",
    "draw",
    "blackbody_rgb",
    "render_engine_params",
    "drawn_station",
    "drawn_bags",
    "field_rng",
]
