"""MuJoCo is an extra (``torchrl-gamma[mujoco]``, in ``recipes``): only Reacher and HalfCheetah
need it. Without it the package imports, the other environments build, and asking for a MuJoCo
environment says what is missing and the command that installs it."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_gamma.envs import ENVIRONMENTS
from torchrl_gamma.recipes.config import ConfigError, validate_config

ROOT = Path(__file__).resolve().parents[1]
MUJOCO_ENVS = ("halfcheetah", "reacher")


def test_mujoco_is_an_extra_that_the_recipes_include():
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    extras = project["optional-dependencies"]
    assert "gymnasium>=1.0" in project["dependencies"]
    assert not any("mujoco" in d for d in project["dependencies"]), project["dependencies"]
    assert extras["mujoco"] == ["gymnasium[mujoco]>=1.0"]
    assert "torchrl-gamma[mujoco]" in extras["recipes"]
    # and so in the benchmarks' and the tests' extras, which include the recipes'
    assert "torchrl-gamma[recipes,ray]" in extras["bench"]
    assert "torchrl-gamma[bench,docs]" in extras["test"]


def test_no_module_of_the_package_imports_mujoco():
    """torchrl_gamma reaches MuJoCo only through Gymnasium's env classes (TorchRL itself loads
    mujoco on import where it is installed, and does without it where it is not)."""
    found = []
    for path in (ROOT / "torchrl_gamma").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            found += [f"{path.name}: {n}" for n in names if n.split(".")[0] == "mujoco"]
    assert found == []


WITHOUT_MUJOCO = """
import importlib, pathlib, sys
sys.modules["mujoco"] = None  # import mujoco -> ImportError, find_spec -> None
import torchrl_gamma
root = pathlib.Path(torchrl_gamma.__file__).parent
for path in sorted(root.rglob("*.py")):
    parts = path.relative_to(root.parent).with_suffix("").parts
    importlib.import_module(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
from torchrl_gamma.envs import make_env
for name in ("pendulum", "mountaincar", "acrobot"):
    make_env(name, seed=0).rollout(3)
for name in {envs!r}:
    try:
        make_env(name)
    except Exception as err:
        print(name, type(err).__name__, str(err).replace("\\n", " "))
    else:
        print(name, "built")
"""


def test_without_mujoco_the_package_imports_and_a_mujoco_env_says_how_to_install_it():
    proc = subprocess.run(
        [sys.executable, "-c", WITHOUT_MUJOCO.format(envs=MUJOCO_ENVS)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines())
    assert set(lines) == set(MUJOCO_ENVS), proc.stdout
    for name, message in lines.items():
        assert message.startswith("DependencyNotInstalled "), (name, message)
        assert "is simulated by mujoco, which is not installed" in message, message
        assert "pip install 'torchrl-gamma[mujoco]'" in message, message


@pytest.mark.parametrize("name", MUJOCO_ENVS)
def test_the_recipe_names_the_extra_before_anything_is_built(name, monkeypatch):
    from hydra import compose, initialize_config_dir

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
        cfg = compose("sac_gmve", overrides=[f"env={name}", "gmve.reward=learned"])
    with pytest.raises(ConfigError) as raised:
        validate_config(cfg)
    gym_id = ENVIRONMENTS[name].gym_id
    assert str(raised.value) == (
        f"env={name}: environment {name!r} ({gym_id}) is simulated by mujoco, which is not "
        "installed: python -m pip install 'torchrl-gamma[mujoco]' (or an env without it: "
        "acrobot, mountaincar, pendulum)"
    )


def test_the_other_envs_need_no_mujoco_in_the_recipe(monkeypatch):
    from hydra import compose, initialize_config_dir

    monkeypatch.setitem(sys.modules, "mujoco", None)
    with initialize_config_dir(config_dir=str(ROOT / "recipes" / "config"), version_base="1.3"):
        for name in sorted(set(ENVIRONMENTS) - set(MUJOCO_ENVS)):
            validate_config(compose("sac_gmve", overrides=[f"env={name}"]))
