"""The rooms of the project and the arrows between them, read from the code's own imports (ast):
systems/ (what the robot computes from its own sensors) imports neither truth/ (what only the
simulator knows), nor diagrams/ or evaluation/; truth/ imports neither diagrams/ nor
evaluation/; diagrams/ not evaluation/; evaluation/ not gym/ (the Gymnasium interface), gym/
not cli/ (the command lines); nothing
imports scripts/, whose files only call a main of cli/ and do not edit sys.path. Every import
of a room goes through the one installed package, pile_retrieval (pile_retrieval.systems is
systems/, and so on)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROOMS = ("models", "systems", "truth", "diagrams", "evaluation", "gym", "cli", "scripts")
PACKAGE = "pile_retrieval"
# room -> rooms it must not import
FORBIDDEN = {
    "models": {"systems", "truth", "diagrams", "evaluation", "gym", "cli", "scripts"},
    "systems": {"truth", "diagrams", "evaluation", "gym", "cli", "scripts"},
    "truth": {"diagrams", "evaluation", "gym", "cli", "scripts"},
    "diagrams": {"evaluation", "gym", "cli", "scripts"},
    "evaluation": {"gym", "cli", "scripts"},
    "gym": {"cli", "scripts"},
    "cli": {"scripts"},
    "scripts": {"systems", "truth", "diagrams", "evaluation", "gym", "models"},
}


def imported_rooms(path: Path) -> dict:
    """Room (the package under pile_retrieval, else the top-level package) -> first line number,
    of every import in a file."""
    out = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        for n in names:
            parts = n.split(".")
            room = parts[1] if parts[0] == PACKAGE and len(parts) > 1 else parts[0]
            out.setdefault(room, node.lineno)
    return out


@pytest.mark.parametrize("room", ROOMS)
def test_imports_run_one_way(room):
    files = sorted((ROOT / room).rglob("*.py"))
    assert files, f"no Python files under {room}/"
    bad = [
        f"{f.relative_to(ROOT)}:{line} imports {r}/"
        for f in files
        for r, line in imported_rooms(f).items()
        if r in FORBIDDEN[room]
    ]
    assert not bad, "\n".join(bad)


def test_every_import_goes_through_the_namespace():
    files = sorted(f for room in ROOMS + ("tests",) for f in (ROOT / room).rglob("*.py"))
    bad = [
        f"{f.relative_to(ROOT)}:{line} imports {r} outside {PACKAGE}"
        for f in files
        for r, line in _top_level_imports(f).items()
        if r in ROOMS
    ]
    assert not bad, "\n".join(bad)


def _top_level_imports(path: Path) -> dict:
    tree = ast.parse(path.read_text(), str(path))
    out = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                out.setdefault(a.name.split(".")[0], node.lineno)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.setdefault(node.module.split(".")[0], node.lineno)
    return out


def test_scripts_do_not_edit_sys_path():
    bad = [
        str(f.relative_to(ROOT))
        for f in sorted((ROOT / "scripts").glob("*.py"))
        if "sys.path" in f.read_text()
    ]
    assert not bad, bad


def test_the_checker_sees_a_forbidden_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import numpy\nfrom pile_retrieval.truth.relations import on_top\n")
    assert imported_rooms(f) == {"numpy": 1, "truth": 2}
