"""models/meshes.py on hand-written files: what a user's tools write loads whole."""

from pathlib import Path

import numpy as np
import pytest

from pile_retrieval.models import meshes

# A 0.1 x 0.06 x 0.1 m box: its corners, and its six sides as quads (counter-clockwise seen
# from outside, 1-based as OBJ counts).
BOX_V = [[x, y, z] for x in (-0.05, 0.05) for y in (-0.03, 0.03) for z in (0.0, 0.1)]
QUADS = [[1, 2, 4, 3], [5, 7, 8, 6], [1, 5, 6, 2], [3, 4, 8, 7], [1, 3, 7, 5], [2, 6, 8, 4]]
VOLUME = 0.1 * 0.06 * 0.1


def _obj(path: Path, faces, normals: bool = False) -> Path:
    lines = [f"v {x} {y} {z}" for x, y, z in BOX_V]
    if normals:
        lines.append("vn 0 0 1")
    lines += ["f " + " ".join(str(i) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


def _volume(V, F) -> float:
    a, b, c = (V[F[:, k]] for k in range(3))
    return abs(float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum())) / 6


@pytest.mark.parametrize(
    "faces",
    [
        QUADS,  # all quads (Blender's default)
        QUADS[:3]
        + [[f[0], f[1], f[2]] for f in QUADS[3:]]  # quads and triangles mixed
        + [[f[0], f[2], f[3]] for f in QUADS[3:]],
    ],
)
def test_polygon_faces_are_triangulated_not_dropped(tmp_path, faces):
    V, F = meshes.read_mesh(_obj(tmp_path / "box.obj", faces))
    assert F.shape == (12, 3) and _volume(V, F) == pytest.approx(VOLUME)


def test_an_obj_whose_faces_name_no_normals_renders_from_a_copy(tmp_path):
    # A "vn" line that no face uses: Drake's renderer would refuse the file itself.
    path = _obj(tmp_path / "box.obj", QUADS, normals=True)
    copy = meshes.render_mesh(path, cache_dir=tmp_path / "cache")
    assert copy != path and copy.parent == tmp_path / "cache"
    V, F = meshes.read_mesh(copy)
    assert F.shape == (12, 3) and _volume(V, F) == pytest.approx(VOLUME)
    # Faces naming a normal at every corner: the file itself.
    named = tmp_path / "named.obj"
    lines = [
        ln if not ln.startswith("f ") else "f " + " ".join(f"{i}//1" for i in ln.split()[1:])
        for ln in path.read_text().splitlines()
    ]
    named.write_text("\n".join(lines) + "\n")
    assert meshes.render_mesh(named, cache_dir=tmp_path / "cache") == named


def test_a_folder_given_as_the_mesh_is_not_a_file(tmp_path):
    (tmp_path / "sub.obj").mkdir()
    with pytest.raises(meshes.MeshError, match="not a file"):
        meshes.read_mesh(tmp_path / "sub.obj")
