"""The distribution installs one import package, pile_retrieval, and its console entry point:
the wheel built from this checkout holds nothing at the top level of site-packages but
pile_retrieval/ and its dist-info, every room as a subpackage, and the shipped data files."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> zipfile.ZipFile:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (path,) = out.glob("pile_retrieval-*.whl")
    return zipfile.ZipFile(path)


def test_only_pile_retrieval_goes_into_site_packages(wheel):
    tops = {name.split("/")[0] for name in wheel.namelist()}
    dist_info = {t for t in tops if t.endswith(".dist-info")}
    assert tops - dist_info == {"pile_retrieval"}
    assert len(dist_info) == 1 and dist_info.pop().startswith("pile_retrieval-")


def test_every_room_and_the_shipped_models_are_in_the_package(wheel):
    names = set(wheel.namelist())
    for room in ("systems", "truth", "diagrams", "evaluation", "models", "cli", "gym"):
        assert f"pile_retrieval/{room}/__init__.py" in names, room
    assert "pile_retrieval/models/scenarios/hierarchical_line.yaml" in names
    assert not any(n.startswith("pile_retrieval/models/generated/") for n in names)


def test_the_console_entry_point_is_declared(wheel):
    (ep,) = [n for n in wheel.namelist() if n.endswith("entry_points.txt")]
    text = wheel.read(ep).decode()
    assert "[console_scripts]" in text and "pile-retrieval = pile_retrieval.cli:main" in text
