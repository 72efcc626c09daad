"""Object meshes for the simulator: any triangle mesh a user gives, made ready for Drake.

A household object's spec (models/household.py) names a mesh file, written by any tool. Drake
renders OBJ files only, and only with normals; its contact engine wants convex pieces. So:

    read_mesh        vertices and triangles of any file Open3D reads (OBJ, PLY, STL, OFF, glTF);
                     an OBJ with faces of more than three corners (quads, as Blender writes)
                     through Drake's reader, which triangulates them (Open3D drops them);
    render_mesh      the file itself when Drake can render it (an OBJ whose every face names
                     normals), else an OBJ copy with vertex normals (Open3D computes them),
                     cached;
    convex_pieces    a convex decomposition (V-HACD, through the `vhacdx` binding), cached: a
                     mug's cavity stays open (the jaws of a rim grasp reach into it), which the
                     convex hull would fill, and its handle is its own pieces;
    mass_properties  the spatial inertia of the pieces at the object's mass.

Caches live in models/generated/ (git-ignored), keyed by a digest of the mesh file's bytes and
the decomposition settings, so a changed mesh is decomposed again.
"""

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pile_retrieval.models.files import written_whole

GENERATED_DIR = Path(__file__).resolve().parent / "generated"
# Mesh files read_mesh reads (through Open3D).
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".gltf", ".glb")
# Part of every cache key: raised whenever what read_mesh returns for a file changes, so that
# cached files derived from the old output are not reused.
MESH_FORMAT_VERSION = 2


class MeshError(ValueError):
    """A mesh file that cannot be used; the message names the file."""


@dataclass(frozen=True)
class DecompositionParams:
    # V-HACD settings: most convex pieces, voxels of the volume, fill mode of the voxelisation.
    max_pieces: int = 16
    resolution: int = 50000
    fill_mode: str = "flood"
    # Vertices per piece at most.
    max_vertices: int = 64


def _digest(path: Path, extra: str = "") -> str:
    h = hashlib.sha1(path.read_bytes())
    h.update(f"{MESH_FORMAT_VERSION}/{extra}".encode())
    return h.hexdigest()[:12]


def read_mesh(path) -> tuple:
    """(V (N, 3) float, F (M, 3) int) of a triangle mesh file; MeshError when there is none."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise MeshError(
            f"{path}: mesh file not found" if not path.exists() else f"{path}: not a file"
        )
    if path.suffix.lower() == ".obj" and _obj_faces(path)[0]:
        V, F = _read_obj_polygons(path)
    else:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            mesh = o3d.io.read_triangle_mesh(str(path))  # type: ignore[arg-type]
        V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.triangles, int)
    if len(V) < 3 or len(F) < 1:
        raise MeshError(
            f"{path}: no triangle mesh in the file (read {len(V)} vertices, "
            f"{len(F)} triangles; formats: {', '.join(MESH_SUFFIXES)})"
        )
    if not np.all(np.isfinite(V)):
        raise MeshError(f"{path}: vertex coordinates are not all finite")
    return V, F


def _obj_faces(path: Path) -> tuple:
    """(some face has more than three corners, every face names a normal at each corner) of
    an OBJ file."""
    polygons, normals, faces = False, True, 0
    with open(path, errors="replace") as f:
        for line in f:
            if not line.startswith("f "):
                continue
            faces += 1
            corners = line.split()[1:]
            polygons |= len(corners) > 3
            normals &= all(c.count("/") == 2 and c.rsplit("/", 1)[1] != "" for c in corners)
    return polygons, normals and faces > 0


def _read_obj_polygons(path: Path) -> tuple:
    """(V, F) of an OBJ with polygon faces, triangulated by Drake's OBJ reader."""
    from pydrake.geometry import ReadObjToTriangleSurfaceMesh

    try:
        mesh = ReadObjToTriangleSurfaceMesh(str(path))
    except RuntimeError as e:
        raise MeshError(f"{path}: {str(e).strip().splitlines()[0]}") from None
    V = np.array([mesh.vertex(i) for i in range(mesh.num_vertices())], float).reshape(-1, 3)
    F = np.array(
        [[mesh.element(i).vertex(k) for k in range(3)] for i in range(mesh.num_triangles())], int
    ).reshape(-1, 3)
    return V, F


def render_mesh(path, cache_dir=None) -> Path:
    """A file Drake's Mesh can render for `path`: the file itself when it is an OBJ whose every
    face names normals, else an OBJ copy with area-weighted vertex normals in the cache."""
    import open3d as o3d

    path = Path(path)
    if path.suffix.lower() == ".obj" and _obj_faces(path)[1]:
        return path
    cache = Path(cache_dir or GENERATED_DIR)
    out = cache / f"{path.stem}_{_digest(path, 'render')}.obj"
    if not out.exists():
        V, F = read_mesh(path)
        mesh = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(F.astype(np.int32))
        )
        mesh.compute_vertex_normals()
        cache.mkdir(parents=True, exist_ok=True)
        with (
            written_whole(out, ".obj") as tmp,
            o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error),
        ):
            o3d.io.write_triangle_mesh(
                str(tmp),  # type: ignore[arg-type]
                mesh,
                write_vertex_normals=True,
                write_triangle_uvs=False,
            )
    return out


def convex_pieces(
    path, params: DecompositionParams = DecompositionParams(), cache_dir=None
) -> list:
    """Convex decomposition of the mesh in `path`: a list of (K_i, 3) vertex arrays, each the
    vertices of one convex piece, in the mesh's frame. Cached."""
    path = Path(path)
    cache = Path(cache_dir or GENERATED_DIR)
    out = cache / f"{path.stem}_{_digest(path, repr(sorted(asdict(params).items())))}.hulls.npz"
    if out.exists():
        with np.load(out) as z:
            return np.split(z["points"], np.cumsum(z["sizes"])[:-1])
    import vhacdx

    V, F = read_mesh(path)
    hulls = vhacdx.compute_vhacd(
        V,
        F.astype(np.uint32),
        maxConvexHulls=params.max_pieces,
        resolution=params.resolution,
        fillMode=params.fill_mode,
        maxNumVerticesPerCH=params.max_vertices,
        asyncACD=False,
    )
    pieces = [np.asarray(p, float) for p, _ in hulls if _is_solid(np.asarray(p, float))]
    if not pieces:
        raise MeshError(
            f"{path}: the convex decomposition found no solid piece (is the mesh "
            f"a closed or nearly closed surface?)"
        )
    cache.mkdir(parents=True, exist_ok=True)
    with written_whole(out, ".npz") as tmp:
        np.savez(tmp, points=np.concatenate(pieces), sizes=[len(p) for p in pieces])
    return pieces


def _is_solid(points: np.ndarray, min_thickness: float = 1e-4) -> bool:
    """A piece with some volume: its points do not all lie in one plane."""
    if len(points) < 4:
        return False
    d = points - points.mean(axis=0)
    return bool(np.linalg.svd(d, compute_uv=False)[-1] / np.sqrt(len(points)) > min_thickness)


def mass_properties(pieces: list, mass: float):
    """SpatialInertia (about the mesh frame's origin) of the union of the convex pieces,
    uniform density, total `mass` (overlaps between pieces count twice; V-HACD's barely
    overlap)."""
    from pydrake.geometry import Convex
    from pydrake.multibody.tree import CalcSpatialInertia, SpatialInertia

    total = None
    for k, p in enumerate(pieces):
        M = CalcSpatialInertia(Convex(np.asfortranarray(p.T), f"piece_{k}"), 1.0)
        if total is None:
            total = M
        else:
            total += M
    if total is None or total.get_mass() <= 0:
        raise MeshError("no piece with volume")
    return SpatialInertia(mass, total.get_com(), total.get_unit_inertia())


def pieces_volume(pieces: list) -> float:
    """Sum of the pieces' volumes, m^3."""
    from scipy.spatial import ConvexHull

    return float(sum(ConvexHull(p).volume for p in pieces))
