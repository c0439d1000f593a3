"""The regression gate on the real regression protocol (marker `slow`, about 3 minutes):
a constant GraphIRL reward must fail against the committed baseline.

That an unchanged tree passes is what `.ci/run` checks on every submission (`irlbench regress`).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import RayExecutor, run_protocol
from irlbench.reports.regression import baseline_path, compare, read_baseline
from irlbench.reports.tables import curves_frame, finals_frame

pytestmark = pytest.mark.slow


def test_constant_reward_fails_the_gate(tmp_path, monkeypatch):
    text = (Path(load_protocol("regression").path).read_text()
            .replace('methods = ["env_reward", "graphirl"]', 'methods = ["graphirl"]'))
    path = tmp_path / "regression.toml"
    path.write_text(text)
    proto = load_protocol(path)
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).resolve().parents[1]))
    ex = RayExecutor(num_cpus=2, setup_hook="tests.broken_reward.install")
    try:
        summary = run_protocol(proto, "smoke", tmp_path / "out", ex, measure=())  # the gate reads success only
    finally:
        ex.close()
    assert not summary.failures, summary.failures
    result = compare(read_baseline(baseline_path("regression")),
                     finals_frame(curves_frame(tmp_path / "out", "regression", "smoke")))
    verdict = dict(zip(result.table.method, result.table.verdict))
    assert verdict["graphirl"] == "REGRESSED", result.render()
    assert not result.passed
