"""An outside package adds a method through the ``irlbench.methods`` entry point and runs in a protocol.

The package is ``tests/fixtures/plugin_pkg`` (its own pyproject.toml, nothing of it in this
repository's code). The test installs it the way a user would, with pip, offline and without
dependencies, into a temporary folder; puts that folder on ``sys.path``; rescans the entry points;
and runs an unchanged protocol that names the new method, on the toy task, in-process.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from irlbench.methods.registry import get_learner, names, rescan_plugins
from irlbench.methods.testing import check_learner
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.protocols.spec import RunResult
from tests.methods.test_conformance import video_demos
from tests.toy_task import toy_protocol

FIXTURE = Path(__file__).parents[1] / "fixtures" / "plugin_pkg"

PROTOCOL = toy_protocol("toy-plugin", ["env_reward", "plugin_progress"])


@pytest.fixture(scope="module")
def installed_plugin(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plugin")
    src, site = tmp / "src", tmp / "site"
    shutil.copytree(FIXTURE, src, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__"))
    # Build and install from a copy, so the build's leftovers never land in the repository.
    proc = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                           "--no-index", "--disable-pip-version-check", "--target", str(site), str(src)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (next(site.glob("*.dist-info")) / "entry_points.txt").read_text().count("irlbench.methods") == 1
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
    check_learner("plugin_progress", video_demos(6))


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
