"""The code's shape: small files, imports that only run down the floors, no circles, and a
package that imports with its core dependencies alone."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "torchrl_gamma"
# floors, lowest first: a module may import from its own subpackage and from lower floors only
FLOORS = {
    "_checks": 0,
    "functional": 1,
    "modules": 2,
    "objectives": 3,
    "value": 3,
    "envs": 3,
    "validation": 3,
    "": 4,  # the package face, torchrl_gamma/__init__.py
    "recipes": 5,  # the recipes' building blocks
}
MAX_LINES = 500
# what only the recipes, the benchmarks, the docs or the tests use: never needed to import us
EXTRAS_ONLY = (
    "hydra",
    "omegaconf",
    "tqdm",
    "matplotlib",
    "wandb",
    "ray",
    "rliable",
    "pandas",
    "mujoco",
)


def _module(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _subpackage(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def _imports(path: Path) -> list[str]:
    """torchrl_gamma modules imported at module level (not inside functions)."""
    found = []
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append(node.module)
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names]
    return [m for m in found if m == "torchrl_gamma" or m.startswith("torchrl_gamma.")]


MODULES = {_module(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def test_no_file_outside_the_tests_is_longer_than_500_lines():
    long = {}
    for folder in ("torchrl_gamma", "recipes", "benchmarks", "docs"):
        for path in (ROOT / folder).rglob("*.py"):
            n = len(path.read_text(encoding="utf-8").splitlines())
            if n > MAX_LINES:
                long[path.relative_to(ROOT).as_posix()] = n
    assert long == {}, f"split these by concern: {long}"


def test_every_subpackage_has_a_floor():
    assert {_subpackage(m) for m in MODULES} <= set(FLOORS)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_run_down_the_floors(module):
    own = _subpackage(module)
    for target in _imports(MODULES[module]):
        other = _subpackage(target)
        if other == own:
            continue
        assert FLOORS[other] < FLOORS[own], (
            f"{module} (floor {FLOORS[own]}) imports {target} (floor {FLOORS[other]}): "
            "imports may only go to lower floors"
        )


def test_no_import_circles():
    graph = {m: {t for t in _imports(p) if t in MODULES and t != m} for m, p in MODULES.items()}
    # a package's __init__ importing its own submodules is how it re-exports them; a submodule
    # importing its package's __init__ back would close a circle
    seen, stack, circles = set(), [], []

    def visit(node):
        if node in stack:
            circles.append(stack[stack.index(node) :] + [node])
            return
        if node in seen:
            return
        seen.add(node)
        stack.append(node)
        for nxt in sorted(graph[node]):
            visit(nxt)
        stack.pop()

    for module in sorted(graph):
        visit(module)
    assert circles == []


def test_the_package_imports_without_the_extras():
    """Every torchrl_gamma module imports with hydra, tqdm, matplotlib, wandb, Ray, rliable
    and pandas hidden: they belong to the recipes', benchmarks' and docs' extras."""
    code = (
        "import importlib, sys\n"
        f"for name in {EXTRAS_ONLY!r}:\n"
        "    sys.modules[name] = None  # import name -> ImportError\n"
        f"for module in {sorted(MODULES)!r}:\n"
        "    importlib.import_module(module)\n"
        "print('ok')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]


@pytest.mark.slow
def test_the_wheel_and_sdist_build_and_pass_twine_check(tmp_path):
    """``python -m build`` and ``twine check``; the wheel holds the package and nothing else
    (installing it alone in a fresh venv and running the README example: scripts/check_wheel.sh)."""
    import zipfile

    build = [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(tmp_path), str(ROOT)]
    proc = subprocess.run(build, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    dists = sorted(str(p) for p in tmp_path.iterdir())
    twine = subprocess.run(
        [sys.executable, "-m", "twine", "check", *dists], capture_output=True, text=True
    )
    assert twine.returncode == 0 and twine.stdout.count("PASSED") == 2, twine.stdout
    (wheel,) = tmp_path.glob("*.whl")
    tops = {name.split("/")[0] for name in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"torchrl_gamma"}
