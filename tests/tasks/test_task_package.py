"""The tasks package: cheap to import, registers every gymnasium id on import, and its MuJoCo task modules
stand on the shared ``irlbench.tasks.mujoco`` package without importing each other or each other's private names."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import pytest

import irlbench.tasks

TASKS_DIR = Path(irlbench.tasks.__file__).parent
TASK_MODULES = {  # one file per MuJoCo task
    "irlbench.tasks.xarm.reach": TASKS_DIR / "xarm" / "reach.py",
    "irlbench.tasks.xarm.push": TASKS_DIR / "xarm" / "push.py",
    "irlbench.tasks.xarm.peg_in_box": TASKS_DIR / "xarm" / "peg_in_box.py",
    "irlbench.tasks.pusher.state_pusher": TASKS_DIR / "pusher" / "state_pusher.py",
}


def _imports(path: Path) -> list[tuple[str, str]]:
    """(module, name) of every ``from module import name`` in a file (name "" for ``import module``)."""
    out: list[tuple[str, str]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out += [(node.module, alias.name) for alias in node.names]
        elif isinstance(node, ast.Import):
            out += [(alias.name, "") for alias in node.names]
    return out


def test_import_registers_every_gym_id_without_loading_mujoco_or_pymunk():
    code = (
        "import sys, gymnasium as gym, irlbench.tasks\n"
        "print(sorted(i for i in gym.registry if i.startswith('irlbench/')))\n"
        "print('mujoco' in sys.modules, 'pymunk' in sys.modules)\n"
        "env = gym.make('irlbench/XArmReach-v0')\n"
        "print(type(env.unwrapped).__name__, env.spec.max_episode_steps)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.splitlines()
    assert eval(out[0]) == sorted(irlbench.tasks.GYM_ENVS) and len(irlbench.tasks.GYM_ENVS) == 12
    assert out[1] == "False False"  # registration names entry points; the modules load at gym.make
    assert out[2] == "ReachEnv 50"


def test_register_gym_envs_is_idempotent():
    before = {i: gym.spec(i) for i in irlbench.tasks.GYM_ENVS}
    irlbench.tasks.register_gym_envs()
    irlbench.tasks.register_gym_envs()
    assert {i: gym.spec(i) for i in irlbench.tasks.GYM_ENVS} == before
    gym.register_envs(irlbench.tasks)  # the documented idiom (a no-op)


@pytest.mark.parametrize("gym_id", sorted(irlbench.tasks.GYM_ENVS))
def test_every_gym_entry_point_names_its_task_env(gym_id):
    module, _, cls = irlbench.tasks.GYM_ENVS[gym_id]["entry_point"].partition(":")
    assert module.startswith("irlbench.tasks.") and cls.endswith("Env")
    source = TASKS_DIR.joinpath(*module.split(".")[2:]).with_suffix(".py").read_text()
    assert f"class {cls}(" in source


@pytest.mark.parametrize("module", sorted(TASK_MODULES))
def test_task_modules_import_the_shared_package_not_each_other(module):
    imported = _imports(TASK_MODULES[module])
    siblings = set(TASK_MODULES) - {module}
    assert not [m for m, _ in imported if m in siblings]
    assert any(m.startswith("irlbench.tasks.mujoco.") for m, _ in imported)


def test_no_private_name_is_imported_across_task_modules():
    files = sorted(TASKS_DIR.glob("mujoco/*.py")) + sorted(TASKS_DIR.glob("xarm/*.py")) + sorted(
        TASKS_DIR.glob("pusher/*.py"))
    private = [(f.name, m, n) for f in files for m, n in _imports(f)
               if m.startswith("irlbench.") and n.startswith("_")]
    assert private == []
    shared = [m for f in sorted(TASKS_DIR.glob("mujoco/*.py")) for m, _ in _imports(f)]
    assert not [m for m in shared if m.startswith(("irlbench.tasks.xarm", "irlbench.tasks.pusher"))]
