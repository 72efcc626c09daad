"""What the simulator knows about each bag: one BagState per bag, from the station's outputs.

Nothing here is available to the robot; the oracle, the scripted planner, the success check and
the scores of perception read it (truth/), the robot's systems (systems/) never do.

A BagState describes the bag as a union of boxes ("cells"): a lumped bag's rigid cells, or, for
an FEM bag, the best-fit box of its mesh (its reference box moved by the best rigid fit of the
current vertices). A household object of the pile has a BagState too: its one cell is the box
of its mesh's bounds in its frame O, and its `vertices` are points spread over its surface. Its
footprint is what a camera above the table could see of it: the faces of the cells that look up
(a flat cell's top face; a tilted cell's top and the side that tilts up; a cell on its side or
upside down, the faces that now look up; never a face looking down, which for a tilted cell
would reach further out than the bag's rounded side).

Frames: W world (z up, table top z = 0); B a bag's frame (its centre, x along its length, y its
width, z its thickness); C_k the frame of cell k (its centre).
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

from pile_retrieval.models.bags import lumped_bag_pose


@dataclass
class BagState:
    """One bag as the simulator sees it."""

    name: str
    # Length (x), width (y) and thickness (z) of the bag (its spec), m.
    size: np.ndarray
    # Pose of the bag frame B in W.
    X_WB: RigidTransform
    # The boxes that make up the bag: [(X_WC 4x4, (lx, ly, lz))], in order along its length.
    cells: list
    # Largest speed of any cell centre or mesh vertex, m/s (nan when not known).
    speed: float = 0.0
    # FEM bags: the mesh vertices in W, (N, 3); objects: points on their surface in W; None
    # for lumped bags.
    vertices: np.ndarray | None = None
    # Objects: the pose of the object's mesh frame O in W; None for bags.
    X_WO: RigidTransform | None = None

    @property
    def is_object(self) -> bool:
        return self.X_WO is not None

    @property
    def centers(self) -> np.ndarray:
        """(n, 3) cell centres in W."""
        return np.array([np.asarray(X)[:3, 3] for X, _ in self.cells])

    @property
    def p_WO(self) -> np.ndarray:
        """The bag's centre in W: the mean of its cell centres (of its vertices, FEM); an
        object's: the centre of its box."""
        if self.X_WO is not None:
            return np.asarray(self.X_WB.translation(), float)
        if self.vertices is not None:
            return self.vertices.mean(axis=0)
        return self.centers.mean(axis=0)

    @property
    def top_z(self) -> float:
        if self.vertices is not None:
            return float(self.vertices[:, 2].max())
        return float(np.max(self.centers[:, 2]) + 0.5 * self.size[2])

    @property
    def bottom_z(self) -> float:
        if self.vertices is not None:
            return float(self.vertices[:, 2].min())
        return float(np.min(self.centers[:, 2]) - 0.5 * self.size[2])

    def top_points(self, spacing: float = 0.004) -> np.ndarray:
        """(N, 3) points in W on the faces of the cells that look up (box_points_from_above):
        the bag's footprint from above, whichever way up it lies."""
        return np.vstack([box_points_from_above(X, s, spacing) for X, s in self.cells])


@dataclass
class BagLayout:
    """Where one bag's state is found in the station's outputs."""

    name: str
    size: list
    # Lumped: indices into "body_poses" / "body_spatial_velocities" of its cells, along x.
    bodies: list = field(default_factory=list)
    # FEM: its GeometryId in "deformable_positions" and its reference (start) vertices (N, 3).
    geometry_id: object = None
    reference_vertices: np.ndarray | None = None
    # Objects (one body in `bodies`): points on the surface in O (N, 3) and the centre of the
    # box of the mesh's bounds in O (its axes are O's).
    surface_O: np.ndarray | None = None
    p_OB: np.ndarray | None = None


def box_points_from_above(X_WC, size, spacing: float = 0.004) -> np.ndarray:
    """(N, 3) points in W on every face of a box whose outward normal points up (z > 0): what
    is seen of it from straight above. For a box lying flat that is its top face; for one
    tilted, on its side or upside down, the faces that now look up, so that the points cover
    the box's whole shadow on the table at the height of its upper surface (the local +z face
    alone would be a sliver for a bag on its side and the underside for one upside down)."""
    X = X_WC.GetAsMatrix4() if hasattr(X_WC, "GetAsMatrix4") else np.asarray(X_WC)
    R, p = X[:3, :3], X[:3, 3]
    half = np.asarray(size, float) / 2
    out = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            if sign * R[2, axis] <= 1e-9:  # its normal, sign * R[:, axis], is level or down
                continue
            a, b = [k for k in range(3) if k != axis]
            u = np.linspace(-half[a], half[a], max(2, int(np.ceil(2 * half[a] / spacing)) + 1))
            v = np.linspace(-half[b], half[b], max(2, int(np.ceil(2 * half[b] / spacing)) + 1))
            U, V = np.meshgrid(u, v)
            p_C = np.zeros((U.size, 3))
            p_C[:, a], p_C[:, b], p_C[:, axis] = U.ravel(), V.ravel(), sign * half[axis]
            out.append(p_C @ R.T + p)
    return np.vstack(out) if out else np.zeros((0, 3))


def box_corners(X_WC, size) -> np.ndarray:
    """(8, 3) corners in W of a box of `size` centred at the frame C with pose X_WC (4x4)."""
    X = np.asarray(X_WC)
    s = np.asarray(size, float) / 2
    c = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * s
    return c @ X[:3, :3].T + X[:3, 3]


def lumped_state(layout: BagLayout, body_poses, body_velocities=None) -> BagState:
    """BagState of a lumped bag from the plant's body poses (and spatial velocities)."""
    X = [body_poses[i] for i in layout.bodies]
    L, W, H = (float(v) for v in layout.size)
    cell = (L / len(X), W, H)
    speed = 0.0
    if body_velocities is not None:
        speed = max(
            float(np.linalg.norm(body_velocities[i].translational())) for i in layout.bodies
        )
    return BagState(
        layout.name,
        np.array(layout.size, float),
        lumped_bag_pose(X, L),
        [(x.GetAsMatrix4(), cell) for x in X],
        speed,
    )


def object_state(layout: BagLayout, body_poses, body_velocities=None) -> BagState:
    """BagState of a household object from its body's pose (and spatial velocity)."""
    i = layout.bodies[0]
    X_WO = body_poses[i]
    X = X_WO.GetAsMatrix4()
    speed = 0.0
    if body_velocities is not None:
        assert layout.surface_O is not None
        speed = float(
            np.linalg.norm(body_velocities[i].translational())
            + np.linalg.norm(body_velocities[i].rotational())
            * np.max(np.linalg.norm(layout.surface_O - layout.p_OB, axis=1))
        )
    X_WB = X_WO.multiply(RigidTransform(np.asarray(layout.p_OB, float)))
    size = tuple(float(v) for v in layout.size)
    return BagState(
        layout.name,
        np.array(size),
        X_WB,
        [(X_WB.GetAsMatrix4(), size)],
        speed,
        layout.surface_O @ X[:3, :3].T + X[:3, 3],
        X_WO,
    )


def _box_axes(p0: np.ndarray) -> np.ndarray:
    """R_WB0 of an FEM bag from its reference (start) vertices: principal axes, longest first
    (the bag's length x, width y, thickness z), signed so that vertex 0 (the box corner at
    (-, -, -), see models.bags.box_tet_mesh) has negative coordinates, made right-handed."""
    d = p0 - p0.mean(axis=0)
    _, _, Vt = np.linalg.svd(d, full_matrices=False)
    axes = Vt.copy()
    for k in range(3):
        if d[0] @ axes[k] > 0:
            axes[k] = -axes[k]
    if np.linalg.det(axes) < 0:
        axes[2] = -axes[2]
    return axes.T


def fem_state(layout: BagLayout, vertices: np.ndarray, speed: float = float("nan")) -> BagState:
    """BagState of an FEM bag from its current vertices (N, 3): X_WB is the best-fit rigid
    motion of the mesh from its reference pose (Kabsch), applied to the reference box."""
    p = np.asarray(vertices, float).reshape(-1, 3)
    p0 = np.asarray(layout.reference_vertices, float)
    c, c0 = p.mean(axis=0), p0.mean(axis=0)
    U, _, Vt = np.linalg.svd((p0 - c0).T @ (p - c))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ D @ U.T  # rotation taking the reference mesh to the current one
    X_WB = RigidTransform(RotationMatrix(R @ _box_axes(p0)), c)
    return BagState(
        layout.name,
        np.array(layout.size, float),
        X_WB,
        [(X_WB.GetAsMatrix4(), tuple(float(v) for v in layout.size))],
        speed,
        p,
    )


def bag_states(
    layouts: list, body_poses=None, body_velocities=None, deformable_positions=None
) -> dict:
    """name -> BagState for every bag, from the station's "body_poses",
    "body_spatial_velocities" and "deformable_positions" (a GeometryConfigurationVector)."""
    out = {}
    for lay in layouts:
        if lay.surface_O is not None:
            out[lay.name] = object_state(lay, body_poses, body_velocities)
        elif lay.bodies:
            out[lay.name] = lumped_state(lay, body_poses, body_velocities)
        else:
            q = np.asarray(deformable_positions.value(lay.geometry_id), float)
            out[lay.name] = fem_state(lay, q.reshape(-1, 3))
    return out


def object_layout(
    name: str, body_index: int, spec, n_points: int = 1500, seed: int = 0
) -> BagLayout:
    """The BagLayout of a household object (models/household.ObjectSpec): points spread
    uniformly over its mesh's surface (Open3D, seeded) and the box of the mesh's bounds."""
    import open3d as o3d

    from pile_retrieval.models.meshes import read_mesh

    V, F = read_mesh(spec.mesh)
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32))
    )
    o3d.utility.random.seed(seed)
    pts = np.asarray(mesh.sample_points_uniformly(n_points).points, float)
    lo, hi = V.min(axis=0), V.max(axis=0)
    return BagLayout(name, list(hi - lo), [int(body_index)], surface_O=pts, p_OB=0.5 * (lo + hi))


def layouts_of(handles) -> list:
    """The BagLayout of every bag, then every object, of a built station
    (diagrams.station.StationHandles)."""
    from pydrake.multibody.tree import DeformableBodyIndex  # noqa: F401 (FEM only)

    out = []
    model = handles.plant.deformable_model()
    for spec in handles.scenario.bags:
        cells = handles.bag_cells.get(spec.name) or []
        if cells:
            out.append(BagLayout(spec.name, list(spec.size), [int(c.index()) for c in cells]))
        else:
            body_id = handles.bag_deformables[spec.name]
            body = model.GetBody(body_id)
            ref = np.asarray(body.reference_positions(), float)
            out.append(
                BagLayout(
                    spec.name,
                    list(spec.size),
                    [],
                    model.GetGeometryId(body_id),
                    ref.T if ref.ndim == 2 else ref.reshape(-1, 3),
                )
            )
    for o in handles.scenario.objects:
        out.append(
            object_layout(
                o.name,
                int(handles.object_bodies[o.name].index()),
                handles.scenario.object_spec(o.name),
            )
        )
    return out


def station_bag_states(handles, context) -> dict:
    """name -> BagState of every bag and object of a built station (diagrams.station
    .StationHandles), from its diagram's exported outputs in `context` (the diagram's)."""
    d = handles.diagram

    def port(name: str):
        return d.GetOutputPort(name).Eval(context)

    return bag_states(
        layouts_of(handles),
        port("body_poses"),
        port("body_spatial_velocities"),
        port("deformable_positions"),
    )


def flat_bag(name: str, x: float, y: float, yaw: float, top_z: float, size) -> BagState:
    """A straight one-cell bag lying flat: centre (x, y), long axis at `yaw` (rad) from W's x,
    top face at top_z; for hand-built piles (tests, benchmarks)."""
    from pydrake.math import RollPitchYaw

    size = tuple(float(v) for v in size)
    X = RigidTransform(  # type: ignore[call-overload]
        RollPitchYaw(0.0, 0.0, yaw), [x, y, top_z - size[2] / 2]
    )
    return BagState(name, np.array(size), X, [(X.GetAsMatrix4(), size)])
