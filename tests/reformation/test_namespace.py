"""Every module imports the project's packages by their installed names (``reformation.agents``,
...): a stray ``import agents`` would work from the repository root only, and load a second copy
of the module under another name."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("agents", "coordinator", "protocol", "tui")


def _stray_imports(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
        found += [f"{path.relative_to(ROOT)}:{node.lineno}: {n}" for n in names if n.split(".")[0] in FOLDERS]
    return found


def test_no_module_imports_a_folder_by_its_bare_name():
    sources = [p for d in (*FOLDERS, "reformation", "tests") for p in (ROOT / d).rglob("*.py")]
    assert len(sources) > 100
    assert [line for p in sources for line in _stray_imports(p)] == []


def test_the_folders_are_the_namespace_subpackages():
    import reformation.agents
    import reformation.tui

    assert Path(reformation.agents.__file__).parent == ROOT / "agents"
    assert Path(reformation.tui.__file__).parent == ROOT / "tui"
