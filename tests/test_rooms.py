"""The rooms of the project and the arrows between them, read from the code's own imports (ast):
systems/ (what the robot computes from its own sensors) imports neither truth/ (what only the
simulator knows), nor diagrams/ or evaluation/; truth/ imports neither diagrams/ nor
evaluation/; diagrams/ not evaluation/; nothing imports scripts/, and the scripts, being thin
command lines over an installed project, do not edit sys.path."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROOMS = ("models", "systems", "truth", "diagrams", "evaluation", "scripts")
# room -> rooms it must not import
FORBIDDEN = {"models": {"systems", "truth", "diagrams", "evaluation", "scripts"},
             "systems": {"truth", "diagrams", "evaluation", "scripts"},
             "truth": {"diagrams", "evaluation", "scripts"},
             "diagrams": {"evaluation", "scripts"},
             "evaluation": {"scripts"},
             "scripts": set()}


def imported_rooms(path: Path) -> dict:
    """Top-level package -> first line number, of every import in a file."""
    out = {}
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        for n in names:
            out.setdefault(n.split(".")[0], node.lineno)
    return out


@pytest.mark.parametrize("room", ROOMS)
def test_imports_run_one_way(room):
    files = sorted((ROOT / room).rglob("*.py"))
    assert files, f"no Python files under {room}/"
    bad = [f"{f.relative_to(ROOT)}:{line} imports {r}/"
           for f in files for r, line in imported_rooms(f).items() if r in FORBIDDEN[room]]
    assert not bad, "\n".join(bad)


def test_scripts_do_not_edit_sys_path():
    bad = [str(f.relative_to(ROOT)) for f in sorted((ROOT / "scripts").glob("*.py"))
           if "sys.path" in f.read_text()]
    assert not bad, bad


def test_the_checker_sees_a_forbidden_import(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("import numpy\nfrom truth.relations import on_top\n")
    assert imported_rooms(f) == {"numpy": 1, "truth": 2}
