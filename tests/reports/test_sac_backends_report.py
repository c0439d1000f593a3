"""The backend comparison report: its verdict follows the runs (alike, or differ), from records alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irlbench.protocols.spec import RunResult
from irlbench.tools.sac_backends import agreement, difference_ci, write_report


def _records(out: Path, success: dict[str, list[float]]) -> None:
    """Fake sac-backends records: one task, per backend one final success per seed (0 before training)."""
    for backend, finals in success.items():
        for seed, final in enumerate(finals):
            spec = {"protocol": "sac-backends", "task": "xarm/reach:xarm:standard", "method": "env_reward",
                    "seed": seed, "demos": None, "rl": {"backend": backend, "settings": "sacv2", "net_arch": [8, 8],
                                                        "batch_size": 128, "learning_rate": 1e-3, "tau": 0.01,
                                                        "train_freq": 2, "gradient_steps": 1, "ent_coef_init": 0.1}}
            curve = [{"step": 0, "success": 0.0}, {"step": 100, "success": final / 2}, {"step": 200, "success": final}]
            run_id = f"{backend}{seed}"
            RunResult(run_id=run_id, spec=spec, curve=curve, timings={"env_steps_per_s": 100.0, "rl_s": 2.0},
                      versions={}).save(out / "sac-backends" / "small" / "runs" / f"{run_id}.json")


def test_difference_interval_holds_zero_only_when_the_means_agree():
    lo, hi = difference_ci(np.array([1.0, 1.0, 0.8]), np.array([1.0, 0.9, 0.9]))
    assert lo <= 0 <= hi
    lo, hi = difference_ci(np.ones(5), np.zeros(5))
    assert lo == hi == 1.0


def test_verdict_alike_and_differ(tmp_path):
    _records(tmp_path / "a", {"sbx": [0.9, 1.0, 0.8, 1.0, 0.9], "sb3": [1.0, 0.8, 0.9, 0.9, 1.0]})
    report = write_report(tmp_path / "a", tmp_path / "a-report").read_text()
    assert "Both backends learn alike" in report and "Incomplete" not in report
    assert all((tmp_path / "a-report" / f"sac-backends.{ext}").exists() for ext in ("png", "pdf", "json"))
    _records(tmp_path / "b", {"sbx": [1.0] * 5, "sb3": [0.2, 0.0, 0.1, 0.0, 0.3]})
    table = agreement(tmp_path / "b")
    assert list(table[table.learning].same) == [False, False]
    report = write_report(tmp_path / "b", tmp_path / "b-report").read_text()
    assert "The backends differ at 2 of 2 evaluation steps" in report and "**differ**" in report
