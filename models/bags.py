"""Bean bags, deformable-approximated, generated from a scenario's BagSpec.

Two models (scenario.bag_model):
  lumped  a chain of rigid cells along the bag's length (x of the bag frame) joined by revolute
          hinges about the bag's width axis (y), each hinge with a weak torsional spring, joint
          damping and joint limits, so the bag bends, drapes over bags below and hangs when it is
          pinched in the middle. Collision: a cluster of spheres of radius thickness/2 per cell
          (stable stacks, smooth enough for the finger pads), soft point contact.
          A bag whose spec has a nonzero `bend_deg` (the kidney shape that handling leaves a
          bean bag in) also bends in the table plane: each hinge is then two revolute joints
          in series, about z (in-plane, sprung towards bend_deg) and about y, with a light
          "knuckle" body between them that carries a mitre block filling the wedge that opens
          on the convex side, so the bag's outline stays closed from above.
  fem     a Drake FEM deformable body from a tetrahedral box mesh that this module writes as a
          legacy .vtk file, already placed at the bag's start pose.

Frames: W world; B bag frame (centre of the bag, x along its length, y its width, z its
thickness); C_k the frame of rigid cell k (centre of the cell, aligned with B when flat);
K the knuckle frame at a hinge of an in-plane bending bag (on the hinge axis, turned with the
child cell about z).
"""

import hashlib
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.geometry import Box, CollisionFilterDeclaration, Mesh, Sphere
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.fem import DeformableBodyConfig
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, RevoluteSpring, SpatialInertia

from pile_retrieval.models.files import written_whole
from pile_retrieval.models.world import proximity, visual_instances

GENERATED_DIR = Path(__file__).resolve().parent / "generated"
# Travel of the in-plane hinges either way from straight, degrees (the largest rest bend).
IN_PLANE_LIMIT_DEG = 40.0


@dataclass
class LumpedBagParams:
    # Number of rigid cells along the bag's length (1 = a rigid bag).
    cells: int = 3
    # Torsional stiffness of each hinge, N m / rad (weak: a half bag droops ~15 deg when held).
    hinge_stiffness: float = 0.08
    # Viscous damping of each hinge, N m s / rad (integrated implicitly by SAP).
    hinge_damping: float = 0.01
    # Hinge travel either way, degrees.
    hinge_limit_deg: float = 35.0
    # In-plane hinges (bags with bend_deg != 0 only): torsional stiffness about z towards the
    # rest bend, N m / rad (stiffer than the out-of-plane hinge: the fabric's width resists),
    # damping N m s / rad, travel either way from straight, degrees.
    in_plane_stiffness: float = 0.3
    in_plane_damping: float = 0.02
    in_plane_limit_deg: float = IN_PLANE_LIMIT_DEG
    # Mass of each knuckle body as a fraction of the bag's mass.
    knuckle_mass_fraction: float = 0.02
    # Largest spacing of the collision spheres (radius = thickness / 2) relative to their
    # radius; larger is faster but bumpier.
    sphere_spacing: float = 1.2
    # Point-contact stiffness of the bag surface (N/m) and Hunt-Crossley dissipation (s/m;
    # bean bags do not bounce).
    contact_stiffness: float = 8000.0
    contact_dissipation: float = 10.0
    # Coulomb friction of the bag fabric.
    friction: float = 1.0


@dataclass
class FemBagParams:
    # Tetrahedral grid: number of hexahedral cells along length, width, thickness (each split
    # into 6 tetrahedra). At least 2 in width and thickness: FEM bags touch each other only
    # where the mesh has interior vertices (with one layer, a bag dropped on another falls
    # through it).
    divisions: list[int] = field(default_factory=lambda: [4, 2, 2])
    # Young's modulus (Pa) and Poisson's ratio of the bean-bag material.
    youngs_modulus: float = 3.0e4
    poissons_ratio: float = 0.3
    # Rayleigh damping of the FEM model (mass, stiffness coefficients).
    mass_damping: float = 0.0
    stiffness_damping: float = 0.01
    # Coulomb friction of the bag fabric.
    friction: float = 1.0


def bag_pose(spec) -> RigidTransform:
    """X_WB of a spec's start pose."""
    return RigidTransform(RollPitchYaw(np.radians(spec.rpy_deg)), np.asarray(spec.xyz, float))


def cell_layout(length: float, cells: int):
    """Centres (along the bag's x) and length of equal cells covering [-length/2, length/2]."""
    lc = length / cells
    centers = -length / 2 + lc * (np.arange(cells) + 0.5)
    return centers, lc


def sphere_grid(lx: float, ly: float, r: float, spacing: float) -> np.ndarray:
    """Centres (x, y) of spheres of radius r whose union spans an lx by ly rectangle (minus the
    rounded rim), at most spacing*r apart."""

    def axis(length):
        span = max(length - 2 * r, 0.0)
        n = max(1, int(math.ceil(span / (spacing * r) - 1e-9)) + 1) if span > 0 else 1
        return np.linspace(-span / 2, span / 2, n)

    xs, ys = axis(lx), axis(ly)
    return np.array([(x, y) for x in xs for y in ys])


def add_lumped_bag(
    plant: MultibodyPlant,
    spec,
    label: int,
    params: LumpedBagParams = LumpedBagParams(),
    scene_graph=None,
):
    """Adds bag `spec` as its own model instance (named spec.name) of rigid cells "cell_k".

    Returns (model_instance, [cell bodies in order along x], [hinge joints], for an in-plane
    bending bag the z hinge before the y hinge of each pair). The central cell
    (index cells // 2) is added first so it is the floating base; its default pose is X_WB
    shifted to its centre. With `scene_graph` (the plant's, registered) the bag's own bodies do
    not collide with each other: Drake filters only bodies joined directly, and the cells of an
    in-plane bending bag are joined through a knuckle, so their spheres would overlap on the
    concave side and push the bag straight. An in-plane bending bag therefore needs it."""
    n = int(params.cells)
    if n < 1:
        raise ValueError(f"lumped bag cells must be >= 1, got {n}")
    bend = math.radians(float(spec.bend_deg))
    in_plane = bend != 0.0
    lim_z = math.radians(params.in_plane_limit_deg)
    # Checked before anything is added, so a refused bag leaves the plant as it was.
    if in_plane and scene_graph is None:
        raise ValueError(
            f"bag {spec.name!r} bends in plane (bend_deg != 0): add_lumped_bag "
            "needs the scene graph to filter collisions between its cells"
        )
    if in_plane and abs(bend) > lim_z:
        raise ValueError(
            f"bag {spec.name!r}: bend_deg {spec.bend_deg:.1f} exceeds the "
            f"in-plane hinge travel of {params.in_plane_limit_deg} deg"
        )
    mi = plant.AddModelInstance(spec.name)
    bodies = _add_cells(plant, mi, spec, label, params, in_plane)
    joints = _add_hinges(plant, mi, spec, label, params, bodies, bend if in_plane else None)
    if scene_graph is not None:
        own = plant.CollectRegisteredGeometries(
            [plant.get_body(b) for b in plant.GetBodyIndices(mi)]
        )
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeWithin(own)
        )
    centers, _ = cell_layout(float(spec.size[0]), n)
    base = n // 2
    plant.SetDefaultFloatingBaseBodyPose(
        bodies[base],
        bag_pose(spec) @ RigidTransform([centers[base], 0, 0]),  # type: ignore[call-overload]
    )
    return mi, [bodies[k] for k in range(n)], joints


def _add_cells(plant, mi, spec, label: int, params: LumpedBagParams, in_plane: bool) -> dict:
    """The rigid cells k -> body, each a box visual and a grid of collision spheres; the
    central cell is added first (it becomes the floating base). An in-plane bending bag's
    knuckles take their share of the bag's mass from the cells."""
    n = int(params.cells)
    L, Wd, T = (float(v) for v in spec.size)
    _, lc = cell_layout(L, n)
    m_knuckle = params.knuckle_mass_fraction * spec.mass if in_plane else 0.0
    m_cell = (spec.mass - (n - 1) * m_knuckle) / n
    rgba = (*spec.color, 1.0)
    grid = sphere_grid(lc, Wd, T / 2, params.sphere_spacing)
    prox = proximity(params.friction, params.contact_stiffness, params.contact_dissipation)
    base = n // 2
    bodies = {}
    for k in [base] + [k for k in range(n) if k != base]:
        body = plant.AddRigidBody(
            f"cell_{k}", mi, SpatialInertia.SolidBoxWithMass(m_cell, lc, Wd, T)
        )
        bodies[k] = body
        plant.RegisterVisualGeometry(
            body,
            visual_instances(RigidTransform(), Box(lc, Wd, T), f"cell_{k}_visual", rgba, label),
        )
        for j, (x, y) in enumerate(grid):
            plant.RegisterCollisionGeometry(
                body,
                RigidTransform([x, y, 0.0]),  # type: ignore[call-overload]
                Sphere(T / 2),
                f"cell_{k}_sphere_{j}",
                prox,
            )
    return bodies


def _add_hinges(
    plant, mi, spec, label: int, params: LumpedBagParams, bodies: dict, bend: float | None
) -> list:
    """The hinges between consecutive cells, outwards from the central one: a sprung y hinge
    each, preceded, for an in-plane bending bag (bend: its rest bend, rad), by a sprung z hinge
    and a knuckle body with a mitre block. Returns the joints (z before y in each pair)."""
    n = int(params.cells)
    L, Wd, T = (float(v) for v in spec.size)
    _, lc = cell_layout(L, n)
    base = n // 2
    lim, lim_z = math.radians(params.hinge_limit_deg), math.radians(params.in_plane_limit_deg)
    m_knuckle = params.knuckle_mass_fraction * spec.mass
    joints = []
    for k in range(n):
        if k == base:
            continue
        parent_k = k + 1 if k < base else k - 1
        sign = 1.0 if k > parent_k else -1.0  # hinge at the boundary between the two cells
        parent, child = bodies[parent_k], bodies[k]
        fp = plant.AddFrame(
            FixedOffsetFrame(
                f"hinge_{parent_k}_{k}_on_parent",
                parent.body_frame(),
                RigidTransform([sign * lc / 2, 0, 0]),  # type: ignore[call-overload]
            )
        )
        fc = plant.AddFrame(
            FixedOffsetFrame(
                f"hinge_{parent_k}_{k}_on_child",
                child.body_frame(),
                RigidTransform([-sign * lc / 2, 0, 0]),  # type: ignore[call-overload]
            )
        )
        if bend is not None:
            # parent --z hinge--> knuckle K --y hinge--> child. Turning every child by `bend`
            # about +z away from the base cell curls the bag's ends towards +y (B) when
            # bend > 0.
            rest = sign * bend
            knuckle = plant.AddRigidBody(
                f"knuckle_{parent_k}_{k}",
                mi,
                SpatialInertia.SolidSphereWithMass(m_knuckle, 0.25 * T),
            )
            # Mitre block at the bisector of the two cells (K turned back by half the rest
            # bend), as long as the wedge is wide at the bag's side (W tan(|bend|/2)).
            mitre = Box(Wd * math.tan(0.5 * abs(bend)) + 0.002, Wd, T)
            plant.RegisterVisualGeometry(
                knuckle,
                visual_instances(
                    RigidTransform(RotationMatrix.MakeZRotation(-0.5 * rest)),
                    mitre,
                    f"knuckle_{parent_k}_{k}_visual",
                    (*spec.color, 1.0),
                    label,
                ),
            )
            yaw = plant.AddJoint(
                RevoluteJoint(  # type: ignore[call-overload]
                    f"hinge_z_{parent_k}_{k}",
                    fp,
                    knuckle.body_frame(),
                    [0, 0, 1],
                    -lim_z,
                    lim_z,
                    params.in_plane_damping,
                )
            )
            yaw.set_default_angle(rest)
            plant.AddForceElement(RevoluteSpring(yaw, rest, params.in_plane_stiffness))
            joints.append(yaw)
            fp = knuckle.body_frame()
        joint = plant.AddJoint(
            RevoluteJoint(  # type: ignore[call-overload]
                f"hinge_{parent_k}_{k}", fp, fc, [0, 1, 0], -lim, lim, params.hinge_damping
            )
        )
        plant.AddForceElement(RevoluteSpring(joint, 0.0, params.hinge_stiffness))
        joints.append(joint)
    return joints


def lumped_bag_pose(cell_poses: list, length: float) -> RigidTransform:
    """X_WB of a lumped bag of `length` (m) from the poses X_WC_k of its cells, in order along
    its length: the
    central cell for odd cell counts; for even counts the frame at the middle hinge (on the
    boundary of the two middle cells) turned from the base cell (index n // 2) by half the
    rotation between the two middle cells."""
    n = len(cell_poses)
    if n % 2 == 1:
        return cell_poses[n // 2]
    X_base, X_child = cell_poses[n // 2], cell_poses[n // 2 - 1]
    half = 0.5 * length / n
    R_rel = X_base.rotation().InvertAndCompose(X_child.rotation())
    aa = R_rel.ToAngleAxis()
    R_half = RotationMatrix(AngleAxis(0.5 * aa.angle(), aa.axis()))
    X_WH = X_base @ RigidTransform([-half, 0.0, 0.0])  # type: ignore[call-overload]
    return RigidTransform(X_WH.rotation() @ R_half, X_WH.translation())


# ---------------------------------------------------------------------------------------------
# FEM bags.


def box_tet_mesh(size, divisions):
    """Vertices (N, 3) and tetrahedra (M, 4) of a box [-sx/2, sx/2] x ... split into
    nx*ny*nz hexahedra of 6 tetrahedra each (Kuhn subdivision: conforming across faces,
    all tetrahedra positively oriented)."""
    nx, ny, nz = (int(d) for d in divisions)
    xs = np.linspace(-size[0] / 2, size[0] / 2, nx + 1)
    ys = np.linspace(-size[1] / 2, size[1] / 2, ny + 1)
    zs = np.linspace(-size[2] / 2, size[2] / 2, nz + 1)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    verts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)

    def vid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    # Kuhn: the 6 monotone paths from corner 000 to corner 111.
    paths = [(0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)]
    tet_ids: list[list[int]] = []
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                for path in paths:
                    corner = [0, 0, 0]
                    ids = [vid(i, j, k)]
                    for ax in path:
                        corner[ax] += 1
                        ids.append(vid(i + corner[0], j + corner[1], k + corner[2]))
                    tet_ids.append(ids)
    tets = np.array(tet_ids, dtype=np.int64)
    # Orient every tetrahedron positively.
    a, b, c, d = (verts[tets[:, m]] for m in range(4))
    vol = np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a)
    flip = vol < 0
    tets[flip, 1], tets[flip, 2] = tets[flip, 2].copy(), tets[flip, 1].copy()
    return verts, tets


def tet_volumes(verts, tets) -> np.ndarray:
    a, b, c, d = (verts[tets[:, m]] for m in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def write_vtk(path: Path, verts, tets) -> None:
    """Legacy ASCII VTK unstructured grid of tetrahedra (cell type 10)."""
    lines = [
        "# vtk DataFile Version 3.0",
        "bean bag tetrahedral mesh",
        "ASCII",
        "DATASET UNSTRUCTURED_GRID",
        f"POINTS {len(verts)} double",
    ]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines.append(f"CELLS {len(tets)} {5 * len(tets)}")
    lines += [f"4 {a} {b} {c} {d}" for a, b, c, d in tets]
    lines.append(f"CELL_TYPES {len(tets)}")
    lines += ["10"] * len(tets)
    path.write_text("\n".join(lines) + "\n")


def fem_mesh_file(spec, params: FemBagParams = FemBagParams(), directory=None) -> Path:
    """Writes the bag's tet mesh, already at its start pose in W, and returns the path.
    The default directory is models/generated/ (git-ignored), else a temp dir."""
    verts, tets = box_tet_mesh(spec.size, params.divisions)
    X_WB = bag_pose(spec)
    verts_W = (X_WB.rotation().matrix() @ verts.T).T + X_WB.translation()
    if directory is None:
        directory = GENERATED_DIR
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError:
            directory = Path(tempfile.mkdtemp(prefix="bags_"))
    directory = Path(directory)
    key = "_".join(f"{v:.6f}" for v in [*spec.size, *spec.xyz, *spec.rpy_deg])
    divs = "x".join(str(int(d)) for d in params.divisions)
    digest = hashlib.sha1(key.encode()).hexdigest()[:10]
    path = directory / f"bag_{spec.name}_{divs}_{digest}.vtk"
    with written_whole(path) as tmp:
        write_vtk(tmp, verts_W, tets)
    return path


def add_fem_bag(
    plant: MultibodyPlant, spec, label: int, params: FemBagParams = FemBagParams(), directory=None
):
    """Registers bag `spec` as a FEM deformable body (named spec.name); returns its
    (model_instance, DeformableBodyId). The plant must be discrete (SAP)."""
    path = fem_mesh_file(spec, params, directory)
    volume = float(np.prod(spec.size))
    config = DeformableBodyConfig()
    config.set_youngs_modulus(params.youngs_modulus)
    config.set_poissons_ratio(params.poissons_ratio)
    config.set_mass_density(spec.mass / volume)
    config.set_stiffness_damping_coefficient(params.stiffness_damping)
    config.set_mass_damping_coefficient(params.mass_damping)
    inst = visual_instances(RigidTransform(), Mesh(str(path)), spec.name, (*spec.color, 1.0), label)
    inst.set_proximity_properties(proximity(params.friction, 1e4, 10.0))
    mi = plant.AddModelInstance(spec.name)
    model = plant.mutable_deformable_model()
    return mi, model.RegisterDeformableBody(inst, mi, config, 1.0)
