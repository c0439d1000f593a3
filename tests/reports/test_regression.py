"""The regression gate's decision rule, on constructed seed results."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from irlbench.reports.regression import compare, read_baseline
from irlbench.tasks.errors import ConfigError, CorruptFileError


def finals(values: dict[str, list[float]]) -> pd.DataFrame:
    rows = [{"task": "xarm/reach", "method": m, "seed": s, "success": v}
            for m, vs in values.items() for s, v in enumerate(vs)]
    return pd.DataFrame(rows)


BASE = {"cells": {"xarm/reach|env_reward": [1.0, 1.0, 1.0, 0.9], "xarm/reach|graphirl": [1.0, 0.9, 1.0, 1.0]}}


def test_unchanged_results_pass():
    assert compare(BASE, finals({"env_reward": [1.0, 1.0, 1.0, 0.9], "graphirl": [1.0, 0.9, 1.0, 1.0]})).passed


def test_a_broken_reward_fails_and_the_table_names_it():
    res = compare(BASE, finals({"env_reward": [1.0, 1.0, 0.9, 1.0], "graphirl": [0.0, 0.1, 0.0, 0.0]}))
    assert not res.passed
    verdicts = dict(zip(res.table.method, res.table.verdict))
    assert verdicts == {"env_reward": "ok", "graphirl": "REGRESSED"}
    text = res.render()
    assert "REGRESSED" in text and "FAIL" in text and "graphirl" in text


def test_a_drop_within_the_margin_or_noise_passes():
    # Every seed lower, but by less than the margin: not a regression.
    assert compare(BASE, finals({"env_reward": [0.95, 0.95, 0.95, 0.85], "graphirl": [0.95, 0.85, 0.95, 0.95]})).passed
    # One bad seed among good ones is noise at 4 seeds.
    assert compare(BASE, finals({"env_reward": [1.0, 1.0, 1.0, 0.9], "graphirl": [1.0, 1.0, 0.2, 1.0]})).passed


def test_a_missing_cell_fails():
    res = compare(BASE, finals({"env_reward": [1.0, 1.0, 1.0, 0.9]}))
    assert not res.passed and "missing now" in set(res.table.verdict)


def test_baseline_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="--update-baseline"):
        read_baseline(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    with pytest.raises(CorruptFileError, match="corrupt"):
        read_baseline(bad)
    good = tmp_path / "good.json"
    good.write_text(json.dumps(BASE))
    assert read_baseline(good)["cells"] == BASE["cells"]
