"""Where each role lives (the README's layout table): the shared library in ``toyexp/gcp``, the
experiment plumbing in ``toyexp/plumbing``, the toy experiments in the rest of ``toyexp``.

``toyexp.gcp`` imports nothing else of the project, so Push-T and the tutorial's graders train
through it without the toy experiments; ``toyexp.plumbing`` imports nothing else either, so every
command's sweeps, files and records are the same code. The old places of the moved modules hold
nothing: there is one path to each of them, no re-export.
"""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PROJECT = ("toyexp", "minipusht", "theory", "tutorial")
MOVED = {
    "gcp": ("objectives", "nets", "train", "batched"),
    "plumbing": ("sweep", "records", "files", "cli", "cluster", "claims", "claims_list"),
}


def imports(path: Path) -> set[str]:
    """Every module ``path`` imports (at any depth of the file), relative imports resolved
    against its package."""
    package = path.relative_to(ROOT).parent.parts
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else ()
            module = ".".join([*base, *([node.module] if node.module else [])])
            found.add(module)
            found |= {f"{module}.{alias.name}" for alias in node.names}  # a submodule, or not
    return found


@pytest.mark.parametrize("home", sorted(MOVED))
def test_the_shared_packages_import_nothing_else_of_the_project(home):
    folder = ROOT / "toyexp" / home
    outside = {
        f"{path.relative_to(ROOT)}: {name}"
        for path in sorted(folder.rglob("*.py"))
        for name in imports(path)
        if name.split(".")[0] in PROJECT and not name.startswith(f"toyexp.{home}")
    }
    assert not outside, f"toyexp.{home} reaches outside itself: {sorted(outside)}"


def test_the_moved_modules_have_one_home_and_no_shim():
    for home, names in MOVED.items():
        for name in names:
            new = ROOT / "toyexp" / home / name
            assert new.with_suffix(".py").is_file() or (new / "__init__.py").is_file(), new
            old = ROOT / "toyexp" / name
            assert not old.with_suffix(".py").exists() and not old.exists(), (
                f"toyexp/{name}(.py) is back: toyexp.{name} lives in toyexp.{home} only"
            )
    assert not imports(ROOT / "toyexp" / "__init__.py"), "toyexp/__init__.py re-exports nothing"
