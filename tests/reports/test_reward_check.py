"""The offline reward check: measures, files, the protocols' model cache, the CLI, and its errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest
from irlbench.reports.reward_check import (
    PROFILES,
    CheckProfile,
    alignment_tau,
    parse_overrides,
    reward_check,
    reward_time_tau,
)
from irlbench.tasks.errors import ConfigError, UnknownNameError

from irlbench.cli import main
from tests.toy_task import ToyReachTask

TINY = CheckProfile("tiny", train_demos=6, heldout_demos=3, image_size=16, rollouts=2, fit={
    "graphirl": {"iterations": 30, "embedding_size": 8, "num_frames": 8},
    "xirl": {"encoder": "small_cnn", "iterations": 5, "num_frames": 6, "batch_size": 2},
})


def test_measures():
    assert reward_time_tau(np.arange(10.0)) == pytest.approx(1.0)
    assert reward_time_tau(-np.arange(10.0)) == pytest.approx(-1.0)
    assert np.isnan(reward_time_tau(np.zeros(5)))
    line = [np.linspace(0, 1, n)[:, None] * np.ones((1, 3)) for n in (30, 45, 60)]
    assert alignment_tau(line) > 0.95  # not exactly 1: matches into a longer video repeat indices
    assert alignment_tau([line[0], line[1][::-1]]) < -0.95
    assert parse_overrides({"xirl.iterations": 3, "tcn.view": 1}) == {"xirl": {"iterations": 3}, "tcn": {"view": 1}}
    with pytest.raises(ConfigError, match="METHOD.FIELD=VALUE"):
        parse_overrides({"iterations": 3})


def test_profiles_scale_budgets_only():
    assert set(PROFILES) == {"smoke", "small", "paper"}
    assert PROFILES["paper"].fit == {} and PROFILES["paper"].image_size == 112  # the paper's own defaults
    assert PROFILES["smoke"].image_size < PROFILES["small"].image_size < PROFILES["paper"].image_size


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    out = tmp_path_factory.mktemp("check")
    lines: list[str] = []
    result = reward_check(["env_reward", "graphirl", "xirl"], "toy/reach", TINY, out=out, progress=lines.append)
    return out, result, lines


def test_check_writes_summary_and_figure(checked):
    _, result, lines = checked
    assert [r["method"] for r in result.rows] == ["env_reward", "graphirl", "xirl"]
    for name in ("summary.json", "summary.md", "reward_curves.png", "reward_curves.pdf"):
        assert (result.folder / name).stat().st_size > 0, name
    doc = json.loads((result.folder / "summary.json").read_text())
    assert doc["views"] == ["top"] and doc["successes"] == 2 and doc["failures"] == 2
    rows = {r["method"]: r for r in doc["rows"]}
    assert rows["env_reward"]["tau_demos_mean"] > 0.9 and rows["env_reward"]["gap"] > 0  # the env's own reward
    assert rows["xirl"]["encoder_init"] == "random" and rows["xirl"]["config"]["image_size"] == 16
    assert len(rows["graphirl"]["tau_demos"]) == 3 and 0 <= rows["graphirl"]["separation"] <= 1
    assert "| xirl |" in (result.folder / "summary.md").read_text()
    assert any(line.startswith("fitting xirl") for line in lines)


def test_a_second_check_reuses_the_model_cache(checked):
    out, result, _ = checked
    lines: list[str] = []
    again = reward_check(["xirl"], "toy/reach", TINY, out=out, progress=lines.append)
    assert any(line.startswith("loading xirl") for line in lines)
    assert not any(line.startswith("fitting") for line in lines)
    assert again.rows[0]["tau_demos"] == result.rows[2]["tau_demos"]


def test_a_saved_model_can_be_checked_instead_of_fitted(checked, tmp_path):
    _, first, _ = checked
    folder = first.rows[1]["model"]
    result = reward_check(["graphirl"], "toy/reach", TINY, out=tmp_path, model_dirs={"graphirl": folder})
    assert result.rows[0]["tau_demos"] == first.rows[1]["tau_demos"]


def test_bad_requests_name_the_problem(tmp_path, monkeypatch):
    with pytest.raises(UnknownNameError, match="unknown reward-check profile 'huge'; known: paper, small, smoke"):
        reward_check(["graphirl"], "toy/reach", "huge", out=tmp_path)
    with pytest.raises(UnknownNameError, match="unknown method 'xirll'"):
        reward_check(["xirll"], "toy/reach", TINY, out=tmp_path)
    with pytest.raises(ConfigError, match=re.escape("xirl config has no field 'iters'")):
        reward_check(["xirl"], "toy/reach", TINY, out=tmp_path, overrides={"xirl": {"iters": 3}})
    with pytest.raises(ConfigError, match="overrides for tcn, which is not among the checked methods"):
        reward_check(["xirl"], "toy/reach", TINY, out=tmp_path, overrides={"tcn": {"iterations": 3}})
    monkeypatch.setattr(ToyReachTask, "inputs", frozenset({"frames", "state"}))  # a task without objects
    with pytest.raises(ConfigError, match=re.escape("method 'graphirl' consumes ['boxes'], which task "
                                                    "toy/reach:point:standard does not provide")):
        reward_check(["graphirl"], "toy/reach", TINY, out=tmp_path)


def test_cli_reward_check(tmp_path, capsys):
    argv = ["reward-check", "env_reward,graphirl", "toy/reach", "--out", str(tmp_path), "--set",
            "graphirl.iterations=20", "graphirl.embedding_size=8", "graphirl.num_frames=8"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "| graphirl |" in captured.out and "summary, figure and JSON in" in captured.out
    assert "fitting graphirl" in captured.err
    assert main(["reward-check", "graphirll", "toy/reach", "--out", str(tmp_path)]) == 2
    assert "unknown method 'graphirll'" in capsys.readouterr().err
