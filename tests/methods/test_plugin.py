"""An outside package adds a method through the ``irlbench.methods`` entry point and runs in a protocol.

The package is ``tests/fixtures/plugin_pkg`` (its own pyproject.toml and tests, nothing of it in this
repository's code). The test installs it the way a user would, with pip, offline and without
dependencies, into a temporary folder; runs the package's own tests there, in a fresh process whose
working folder is the copy outside this repository and whose path does not reach it (so they can use
only what irlbench installs: the conformance kit and its tiny demos); puts that folder on ``sys.path``;
rescans the entry points; and runs an unchanged protocol that names the new method, on the toy task,
in-process.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from irlbench.methods.registry import get_learner, names, rescan_plugins
from irlbench.methods.testing import check_learner, tiny_demos
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.protocols.spec import RunResult
from tests.toy_task import toy_protocol

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "fixtures" / "plugin_pkg"

PROTOCOL = toy_protocol("toy-plugin", ["env_reward", "plugin_progress"])


@pytest.fixture(scope="module")
def plugin_install(tmp_path_factory) -> tuple[Path, Path]:
    """(the package's source, copied outside the repository; the folder pip installed it into)."""
    tmp = tmp_path_factory.mktemp("plugin")
    src, site = tmp / "src", tmp / "site"
    shutil.copytree(FIXTURE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    # Build and install from a copy, so the build's leftovers never land in the repository.
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                           "--no-index", "--disable-pip-version-check", "--target", str(site), str(src)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (next(site.glob("*.dist-info")) / "entry_points.txt").read_text().count("irlbench.methods") == 1
    return src, site


def outside_env(site: Path) -> dict[str, str]:
    """The environment of a process that sees irlbench as installed, the plugin, and nothing of this repository."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return {**env, "PYTHONPATH": str(site), "OMP_NUM_THREADS": "1", "PYTHONDONTWRITEBYTECODE": "1",
            "MUJOCO_GL": env.get("MUJOCO_GL", "egl")}


def test_the_plugins_own_tests_pass_outside_the_repository(plugin_install):
    src, site = plugin_install
    assert REPO not in src.resolve().parents
    env = outside_env(site)
    # There, the repository's tests/ cannot be imported: a passing run used only what irlbench installs.
    probe = subprocess.run([sys.executable, "-c", "import importlib.util, os, sys; "
                            "print(importlib.util.find_spec('tests.methods') is None, "
                            f"{str(REPO)!r} in [os.path.abspath(p) for p in sys.path])"],
                           cwd=src, env=env, capture_output=True, text=True)
    assert probe.stdout.split() == ["True", "False"], probe.stdout + probe.stderr
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"],
                          cwd=src, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and "5 passed" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-3000:]
    listed = subprocess.run([sys.executable, "-m", "irlbench", "list", "methods"], cwd=src, env=env,
                            capture_output=True, text=True, timeout=300)
    assert listed.returncode == 0 and "plugin_progress consumes=boxes" in listed.stdout, listed.stderr


@pytest.fixture(scope="module")
def installed_plugin(plugin_install):
    site = plugin_install[1]
    sys.path.insert(0, str(site))
    try:
        yield rescan_plugins()
    finally:
        sys.path.remove(str(site))
        for mod in [m for m in sys.modules if m.startswith("irlbench_plugin_example")]:
            del sys.modules[mod]
        rescan_plugins()


def test_plugin_is_listed_after_a_rescan(installed_plugin):
    assert installed_plugin == ["plugin_progress"]
    assert "plugin_progress" in names()
    learner = get_learner("plugin_progress")
    assert type(learner).__module__ == "irlbench_plugin_example.progress" and learner.consumes == {"boxes"}


def test_plugin_passes_the_conformance_kit(installed_plugin):
    check_learner("plugin_progress", tiny_demos("boxes", 6))


def test_plugin_runs_in_an_unchanged_protocol(installed_plugin, tmp_path):
    path = tmp_path / "toy-plugin.toml"
    path.write_text(PROTOCOL)
    summary = run_protocol(load_protocol(path), "smoke", tmp_path / "out", SerialExecutor())
    assert summary.finished == 2 and not summary.failures, summary.failures
    results = {RunResult.load(p).spec["method"]: RunResult.load(p) for p in (summary.folder / "runs").glob("*.json")}
    plugin = results["plugin_progress"]
    assert plugin.reward_model["method"] == "plugin_progress" and np.isfinite(plugin.final["learned_return"])


def test_a_vanished_plugin_is_dropped_on_rescan(installed_plugin):
    site = next(p for p in sys.path if p.endswith("site") and Path(p, "irlbench_plugin_example").exists())
    sys.path.remove(site)
    try:
        assert rescan_plugins() == [] and "plugin_progress" not in names()
        assert "graphirl" in names()  # built-ins are never dropped
    finally:
        sys.path.insert(0, site)
        assert rescan_plugins() == ["plugin_progress"]
