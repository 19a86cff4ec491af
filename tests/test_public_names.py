"""The house rules of ARCHITECTURE.md that code can check: public names, the import direction, no private imports."""

from __future__ import annotations

import ast
import importlib
import pathlib

import pytest

import faceskin

SRC = pathlib.Path(faceskin.__file__).parent
PACKAGES = ["model", "io", "fit", "render", "synth", "analysis", "edit", "experiments", "export", "viewer"]
# ARCHITECTURE.md's table (with the deviations the README lists): what each package may import
MAY_IMPORT = {
    "model": set(),
    "io": {"model"},
    "geometry": {"model"},
    "rig": {"model", "geometry"},
    "render": {"model", "geometry", "rig", "io"},  # io: the shipped environment maps (render/studio.py)
    "synth": {"model", "geometry", "rig", "render", "io"},
    "fit": {"model", "geometry", "rig", "io"},
    "analysis": {"model", "io", "geometry"},
    "edit": {"model", "analysis", "io", "geometry", "synth"},  # synth: the feature splats and the region masks
    "export": {"model", "io", "geometry"},
    "experiments": {"model", "io", "geometry", "rig", "render", "synth", "fit", "analysis", "edit", "export",
                    "viewer"},  # viewer: the demo's three.js frame (experiments/hero.py)
    # the viewer's assets need the renderer's sum-of-Gaussians table and stretch map, and the dome's lights;
    # its trait sliders (view --db) the trait vectors and the editor
    "viewer": {"model", "io", "export", "geometry", "rig", "render", "analysis", "edit"},
}


def _imports(path: pathlib.Path):
    """(module imported, names imported) of every import statement in a file."""
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []


def _files():
    return sorted(p for p in SRC.rglob("*.py") if "__pycache__" not in p.parts)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_every_listed_public_name_resolves(pkg):
    mod = importlib.import_module(f"faceskin.{pkg}")
    assert mod.__all__, pkg
    for name in mod.__all__:
        assert getattr(mod, name) is not None, f"faceskin.{pkg}.{name}"


def test_no_private_name_is_imported_from_another_module():
    bad = []
    for path in _files():
        for module, names in _imports(path):
            if module.startswith("faceskin.") and module != "faceskin.cli":
                bad += [f"{path.relative_to(SRC)}: {module}.{n}" for n in names if n.startswith("_")]
    assert not bad, bad


def test_imports_point_down_the_architecture_table():
    bad = []
    for path in _files():
        rel = path.relative_to(SRC).parts
        if len(rel) < 2 or rel[0] not in MAY_IMPORT:
            continue
        allowed = MAY_IMPORT[rel[0]] | {rel[0]}
        for module, _ in _imports(path):
            parts = module.split(".")
            if parts[0] != "faceskin" or len(parts) < 2 or parts[1].startswith("_") or parts[1] == "errors":
                continue
            if parts[1] not in allowed:
                bad.append(f"{'/'.join(rel)} imports {module}")
    assert not bad, bad
