"""The package's shape: layers import only the layers below them, modules stay readable, the
method is cited from the repository, and ``import taichi_fpm`` starts nothing heavy."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "taichi_fpm"

# bottom to top; render and solver are peers that must not import each other
LAYERS = {"constants": 0, "motions": 1, "scene": 2, "setup": 3, "solver": 4, "render": 4,
          "runs": 5, "cases": 6, "api": 7, "cli": 8, "__init__": 9}
MAX_LINES = 500


def modules():
    return sorted(p for p in PKG.rglob("*.py") if ".ti_cache" not in p.parts)


def layer_of(path: Path) -> str:
    return path.relative_to(PKG).parts[0].removesuffix(".py")


def imported_layers(path: Path):
    """(line, layer) of every import of another part of the package in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    pkg_parts = path.relative_to(ROOT).with_suffix("").parts[:-1]   # the module's package
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[:len(pkg_parts) - node.level + 1]
                target = list(base) + (node.module.split(".") if node.module else [])
            else:
                target = (node.module or "").split(".")
            names = [target + [a.name] for a in node.names] if len(target) == 1 else [target]
        elif isinstance(node, ast.Import):
            names = [a.name.split(".") for a in node.names]
        else:
            continue
        for t in names:
            if t and t[0] == "taichi_fpm" and len(t) > 1 and t[1] in LAYERS:
                yield node.lineno, t[1]


def test_every_module_is_in_a_layer():
    assert {layer_of(p) for p in modules()} <= set(LAYERS)


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_import_from_a_higher_layer(path):
    own = layer_of(path)
    bad = [(line, t) for line, t in imported_layers(path)
           if t != own and (LAYERS[t] > LAYERS[own] or (LAYERS[t] == LAYERS[own]))]
    assert not bad, f"{path.relative_to(ROOT)} imports a layer above (or beside) {own}: {bad}"


def test_the_layer_check_sees_imports():
    """The check would fail: the runner imports the solver, the solver the scene."""
    assert {"solver", "scene"} <= {t for _, t in imported_layers(PKG / "runs" / "runner.py")}
    assert "scene" in {t for _, t in imported_layers(PKG / "solver" / "simulation.py")}


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_module_over_500_lines(path):
    n = len(path.read_text(encoding="utf-8").splitlines())
    assert n <= MAX_LINES, f"{path.relative_to(ROOT)} has {n} lines"


def test_the_method_is_cited_from_the_repository():
    """Code, docs, scenes and README cite docs/method.md, not documents outside the repo."""
    files = [p for p in modules()] + list((ROOT / "docs").rglob("*.md")) + \
        list((ROOT / "scenes").glob("*.yaml")) + [ROOT / "README.md"] + \
        list((PKG / "cases" / "data").rglob("*.md"))
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in files
            for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
            if "METHOD.md" in line or "TAICHI_NOTES" in line]
    assert not hits, hits
    assert (ROOT / "docs" / "method.md").is_file()


def test_importing_the_package_starts_nothing_heavy():
    code = ("import sys, taichi_fpm as fpm; s = fpm.load_scene('scenes/hydrostatic_tank.yaml'); "
            "print(s.name, 'taichi' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout.split()
    assert out == ["hydrostatic_tank", "False", "False"]
