"""The robot: a KUKA iiwa14 arm and a WSG-50-like parallel-jaw gripper, authored as SDFormat.

The SDF text is generated here from the public figures of the iiwa14 (joint offsets, limits,
masses) so that every number has one place; `add_iiwa` / `add_gripper` parse it into a plant.
Geometry is primitive (cylinders, spheres, capsules, boxes); inertias are those of solid
cylinders / boxes of the link's size and mass.

Frames (all links are aligned with the world at q = 0, the arm standing straight up):
  W   world, origin at the iiwa base, x forward, z up.
  L_i frame of iiwa_link_i, origin on joint i's axis (link 0: the base, at W's origin).
  F   "iiwa_flange": tool flange of link 7, +z pointing out of the flange.
  P   "gripper_body": the palm; welded with P = F.
  G   "gripper_tcp": between the finger pads at the pad centre, +z the approach direction
      (palm -> fingertips), +y the closing direction of the fingers (left finger moves along +y
      to open).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex

IIWA_MODEL_NAME = "iiwa"
GRIPPER_MODEL_NAME = "gripper"
IIWA_NUM_JOINTS = 7
IIWA_JOINT_NAMES = [f"iiwa_joint_{i}" for i in range(1, 8)]

# Height of each joint above the previous one at q = 0 (public iiwa14 figures): joint 1 sits
# 0.1575 above the base, the shoulder (joint 2) 0.36 above it, the elbow (joint 4) 0.42 above
# the shoulder, the wrist (joint 6) 0.40 above the elbow, then 0.081 to joint 7 and 0.045 to
# the flange.
IIWA_JOINT_Z = [0.1575, 0.2025, 0.2045, 0.2155, 0.1845, 0.2155, 0.081]
IIWA_FLANGE_Z = 0.045
# Joint axes in the (world-aligned) link frames at q = 0, as in the public model.
IIWA_AXES = [(0, 0, 1), (0, 1, 0), (0, 0, 1), (0, -1, 0), (0, 0, 1), (0, 1, 0), (0, 0, 1)]
IIWA_LIMITS_DEG = [170, 120, 170, 120, 170, 120, 175]
IIWA_VELOCITY_LIMITS_DEG = [85, 85, 100, 75, 130, 135, 135]
IIWA_EFFORT_LIMITS = [320, 320, 176, 176, 110, 40, 40]
# Link masses (kg), link 0 .. link 7, and link radii for geometry and inertia.
IIWA_MASSES = [5.0, 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2]
IIWA_RADII = [0.10, 0.07, 0.07, 0.065, 0.065, 0.06, 0.06, 0.045]
# Light viscous damping in the joints (N m s / rad); the position control adds its own.
IIWA_JOINT_DAMPING = 0.5

# Radial band around the base's axis (z) within which the arm reaches a top-down grasp of an
# object 0.02-0.15 m high at any yaw (the grasp or its 180-degree twin), lifts it and carries
# it off, m: nearer, the elbow would have to fold past joint 4's limit; farther, the arm is
# stretched out. tests/systems/test_reach.py checks a grid over it.
TOP_DOWN_REACH = (0.42, 0.78)

# Home pose: arm folded back above the base, gripper pointing down, everything outside the
# overhead camera's view of the pile (checked in tests/test_station.py).
IIWA_HOME_Q = np.array([0.0, -0.42, 0.0, -1.78, 0.0, 1.78, 0.0])


@dataclass
class GripperGeometry:
    """The parallel-jaw gripper, metres: the one description of it. The SDF (`gripper_sdf`), the
    grasp filters (systems/grasp_filters.py), pick and place and the grasp metric all read it.

    Frames (see the module docstring): P the palm (= the flange F), G "gripper_tcp" between the
    finger pads at the pad centre, +z_G the approach (palm -> fingertips), +y_G the closing
    direction, +x_G = y_G x z_G across the pads."""

    # Largest opening between the pads (each finger travels half of it).
    max_opening: float = 0.11
    # Finger box: width across the pad (x_G, the pad width), thickness along the closing axis
    # (y_G), length below the palm along the approach (z_G, the pad height).
    finger_size: list[float] = field(default_factory=lambda: [0.03, 0.012, 0.08])
    # Palm box: depth (x_P) and height (z_P, from the flange); its width along the closing axis
    # follows the opening (see palm_size).
    palm_depth: float = 0.05
    palm_height: float = 0.06
    palm_mass: float = 1.0
    finger_mass: float = 0.06
    # Coulomb friction of the pads.
    friction: float = 1.0
    # Hydroelastic modulus of the pads' rubber, Pa: a pad pressing on a rigid household object
    # touches it over a patch (its torsional friction holds a mug by its handle; one point
    # per convex piece lets the mug swing down between the pads). 0: point contact only. Bags
    # have point contact whatever this is.
    pad_hydroelastic_modulus: float = 5.0e6

    @property
    def pad_width(self) -> float:
        """Extent of a pad across the jaw (along x_G), m."""
        return float(self.finger_size[0])

    @property
    def finger_thickness(self) -> float:
        """Extent of one finger along the closing axis y_G, m."""
        return float(self.finger_size[1])

    @property
    def pad_height(self) -> float:
        """Length of a pad along the approach axis z_G, m (G sits at its middle)."""
        return float(self.finger_size[2])

    @property
    def palm_size(self) -> tuple:
        """Palm box (x, y, z): wide enough for both fingers at full opening, 6 mm to spare."""
        return (
            self.palm_depth,
            self.max_opening + 2 * self.finger_thickness + 0.012,
            self.palm_height,
        )

    @property
    def pad_center_z(self) -> float:
        """z of G in P: the middle of the pad."""
        return self.palm_height + 0.5 * self.pad_height

    @property
    def fingertip_z(self) -> float:
        """z of the fingertips in P."""
        return self.palm_height + self.pad_height

    @property
    def tip_offset(self) -> float:
        """How far the fingertips lie beyond G along +z_G, m."""
        return self.fingertip_z - self.pad_center_z


GRIPPER = GripperGeometry()
# PD gains of the finger actuators (N/m, N s/m) and the squeeze force limit (N) per finger.
GRIPPER_KP = 2000.0
GRIPPER_KD = 100.0
GRIPPER_FORCE_LIMIT = 40.0


def _hydro(g: "GripperGeometry") -> str:
    """Compliant-hydroelastic pad properties (SDFormat), or none."""
    if g.pad_hydroelastic_modulus <= 0:
        return ""
    return (
        "<drake:compliant_hydroelastic/>"
        f"<drake:hydroelastic_modulus>{g.pad_hydroelastic_modulus:.6g}</drake:hydroelastic_modulus>"
        "<drake:hunt_crossley_dissipation>5</drake:hunt_crossley_dissipation>"
    )


def _fmt(v) -> str:
    return " ".join(f"{x:.12g}" for x in v)


def _cylinder_inertia(m, r, h):
    ixx = m * (3 * r * r + h * h) / 12.0
    return ixx, ixx, 0.5 * m * r * r


def _box_inertia(m, size):
    x, y, z = size
    return m * (y * y + z * z) / 12.0, m * (x * x + z * z) / 12.0, m * (x * x + y * y) / 12.0


def _inertial(m, com, diag) -> str:
    return (
        f"<inertial><pose>{_fmt(com)} 0 0 0</pose><mass>{m:.6g}</mass><inertia>"
        f"<ixx>{diag[0]:.6g}</ixx><iyy>{diag[1]:.6g}</iyy><izz>{diag[2]:.6g}</izz>"
        f"<ixy>0</ixy><ixz>0</ixz><iyz>0</iyz></inertia></inertial>"
    )


def _material(rgba) -> str:
    return f"<material><diffuse>{_fmt(rgba)}</diffuse></material>"


def iiwa_link_shapes() -> list:
    """[(link name, length, radius)] of the iiwa's collision shapes as iiwa_sdf writes them:
    link i's shape runs `length` along its frame's z from its origin, `radius` round it
    (capsules; the base and the flange are cylinders, inside a capsule of the same size)."""
    lengths = list(IIWA_JOINT_Z) + [IIWA_FLANGE_Z]
    return [(f"iiwa_link_{i}", float(lengths[i]), float(IIWA_RADII[i])) for i in range(8)]


def iiwa_sdf() -> str:
    """SDFormat text of the iiwa14 arm (model 'iiwa'); link i frames sit on joint i."""
    z_joint = np.concatenate([[0.0], np.cumsum(IIWA_JOINT_Z)])  # z of link i frame, i=0..7
    seg_end = list(z_joint[1:]) + [z_joint[7] + IIWA_FLANGE_Z]  # where link i's body ends
    orange, grey = (1.0, 0.45, 0.05, 1.0), (0.55, 0.55, 0.58, 1.0)
    links, joints = [], []
    for i in range(8):
        z0, z1 = z_joint[i], seg_end[i]
        h, r, m = z1 - z0, IIWA_RADII[i], IIWA_MASSES[i]
        rgba = grey if i in (0, 7) else orange
        mid = 0.5 * h
        visual = (
            f"<visual name='body'><pose>0 0 {mid:.6g} 0 0 0</pose><geometry><cylinder>"
            f"<radius>{r:.6g}</radius><length>{h:.6g}</length></cylinder></geometry>"
            f"{_material(rgba)}</visual>"
        )
        if 0 < i < 7:  # rounded joint housing at the far end of the link
            visual += (
                f"<visual name='housing'><pose>0 0 {h:.6g} 0 0 0</pose><geometry><sphere>"
                f"<radius>{r:.6g}</radius></sphere></geometry>{_material(rgba)}</visual>"
            )
        if i == 0 or i == 7:
            collision = (
                f"<collision name='collision'><pose>0 0 {mid:.6g} 0 0 0</pose>"
                f"<geometry><cylinder><radius>{r:.6g}</radius><length>{h:.6g}</length>"
                f"</cylinder></geometry></collision>"
            )
        else:
            collision = (
                f"<collision name='collision'><pose>0 0 {mid:.6g} 0 0 0</pose>"
                f"<geometry><capsule><radius>{r:.6g}</radius><length>{h:.6g}</length>"
                f"</capsule></geometry></collision>"
            )
        inertia = _inertial(m, (0, 0, mid), _cylinder_inertia(m, r, h))
        links.append(
            f"<link name='iiwa_link_{i}'><pose>0 0 {z0:.6g} 0 0 0</pose>{inertia}"
            f"{visual}{collision}</link>"
        )
    for j in range(7):
        lim = np.radians(IIWA_LIMITS_DEG[j])
        vel = np.radians(IIWA_VELOCITY_LIMITS_DEG[j])
        joints.append(
            f"<joint name='{IIWA_JOINT_NAMES[j]}' type='revolute'><parent>iiwa_link_{j}</parent>"
            f"<child>iiwa_link_{j + 1}</child><axis><xyz>{_fmt(IIWA_AXES[j])}</xyz>"
            f"<limit><lower>{-lim:.12g}</lower><upper>{lim:.12g}</upper>"
            f"<effort>{IIWA_EFFORT_LIMITS[j]}</effort><velocity>{vel:.12g}</velocity></limit>"
            f"<dynamics><damping>{IIWA_JOINT_DAMPING}</damping></dynamics></axis></joint>"
        )
    flange = (
        f"<frame name='iiwa_flange' attached_to='iiwa_link_7'>"
        f"<pose relative_to='iiwa_link_7'>0 0 {IIWA_FLANGE_Z} 0 0 0</pose></frame>"
    )
    return (
        "<?xml version='1.0'?><sdf version='1.9'>"
        f"<model name='{IIWA_MODEL_NAME}'>{''.join(links)}{''.join(joints)}{flange}"
        "</model></sdf>"
    )


def gripper_sdf(g: GripperGeometry = GRIPPER, fingers: bool = True) -> str:
    """SDFormat text of the gripper (model 'gripper'), palm frame P at the flange.

    With fingers=False the fingers are folded into the palm as one rigid body of the same
    total mass (used by the controller's gravity-compensation model)."""
    px, py, pz = g.palm_size
    fx, fy, fz = g.finger_size
    dark, pad_rgba = (0.25, 0.25, 0.28, 1.0), (0.15, 0.15, 0.15, 1.0)
    half = 0.5 * g.max_opening
    palm_mass = g.palm_mass if fingers else g.palm_mass + 2 * g.finger_mass
    palm = (
        "<link name='gripper_body'>"
        f"{_inertial(palm_mass, (0, 0, pz / 2), _box_inertia(palm_mass, g.palm_size))}"
        f"<visual name='palm'><pose>0 0 {pz / 2:.6g} 0 0 0</pose><geometry><box><size>"
        f"{_fmt(g.palm_size)}</size></box></geometry>{_material(dark)}</visual>"
        f"<collision name='palm'><pose>0 0 {pz / 2:.6g} 0 0 0</pose><geometry><box><size>"
        f"{_fmt(g.palm_size)}</size></box></geometry></collision></link>"
    )
    tcp = (
        f"<frame name='gripper_tcp' attached_to='gripper_body'>"
        f"<pose relative_to='gripper_body'>0 0 {g.pad_center_z:.6g} 0 0 0</pose></frame>"
    )
    parts = [palm]
    if fingers:
        for side, sign in (("left", 1), ("right", -1)):
            # Finger frame coincides with P at q = 0; its pad's inner face is at y = sign * q.
            c = (0, sign * fy / 2, pz + fz / 2)
            finger = (
                f"<link name='{side}_finger'>"
                f"{_inertial(g.finger_mass, c, _box_inertia(g.finger_mass, g.finger_size))}"
                f"<visual name='pad'><pose>{_fmt(c)} 0 0 0</pose><geometry><box><size>"
                f"{_fmt(g.finger_size)}</size></box></geometry>{_material(pad_rgba)}</visual>"
                f"<collision name='pad'><pose>{_fmt(c)} 0 0 0</pose><geometry><box><size>"
                f"{_fmt(g.finger_size)}</size></box></geometry>"
                f"<drake:proximity_properties><drake:mu_static>{g.friction}</drake:mu_static>"
                f"<drake:mu_dynamic>{g.friction}</drake:mu_dynamic>{_hydro(g)}"
                f"</drake:proximity_properties></collision></link>"
            )
            joint = (
                f"<joint name='{side}_finger_joint' type='prismatic'><parent>gripper_body</parent>"
                f"<child>{side}_finger</child><axis><xyz>0 {sign} 0</xyz>"
                f"<limit><lower>0</lower><upper>{half:.6g}</upper>"
                f"<effort>{GRIPPER_FORCE_LIMIT}</effort><velocity>0.4</velocity></limit>"
                f"<dynamics><damping>0</damping></dynamics></axis></joint>"
            )
            parts += [finger, joint]
    return (
        "<?xml version='1.0'?><sdf version='1.9' xmlns:drake='http://drake.mit.edu'>"
        f"<model name='{GRIPPER_MODEL_NAME}'>{''.join(parts)}{tcp}</model></sdf>"
    )


def add_iiwa(plant: MultibodyPlant, weld_base: bool = True) -> ModelInstanceIndex:
    """Adds the iiwa14 to the plant, base welded at W's origin; returns its model instance."""
    (iiwa,) = Parser(plant).AddModelsFromString(iiwa_sdf(), "sdf")
    if weld_base:
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", iiwa))
    return iiwa


def add_gripper(
    plant: MultibodyPlant,
    iiwa: ModelInstanceIndex,
    gripper_geometry: GripperGeometry = GRIPPER,
    fingers: bool = True,
) -> ModelInstanceIndex:
    """Adds the gripper and welds its palm frame P to the flange F of `iiwa`."""
    (gripper,) = Parser(plant).AddModelsFromString(
        gripper_sdf(gripper_geometry, fingers=fingers), "sdf"
    )
    plant.WeldFrames(
        plant.GetFrameByName("iiwa_flange", iiwa),
        plant.GetFrameByName("gripper_body", gripper),
        RigidTransform(),
    )
    return gripper


def make_controller_plant(
    gripper_geometry: GripperGeometry = GRIPPER, time_step: float = 0.0
) -> MultibodyPlant:
    """A plant of the arm with a rigid gripper (fingers folded in), for gravity compensation
    and kinematics that must not see the bags. Finalized."""
    plant = MultibodyPlant(time_step)
    iiwa = add_iiwa(plant)
    add_gripper(plant, iiwa, gripper_geometry, fingers=False)
    plant.Finalize()
    return plant


if __name__ == "__main__":
    # Writes the generated SDFormat files for inspection: python -m models.robot [DIR]
    import sys
    from pathlib import Path

    out = Path(sys.argv[1] if len(sys.argv) > 1 else "models/generated")
    out.mkdir(parents=True, exist_ok=True)
    (out / "iiwa14.sdf").write_text(iiwa_sdf())
    (out / "gripper.sdf").write_text(gripper_sdf())
    print(f"wrote {out / 'iiwa14.sdf'} and {out / 'gripper.sdf'}")
