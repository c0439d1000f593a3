"""The check of the paper's method ordering against ours."""

from __future__ import annotations

import pandas as pd
import pytest

from irlbench.reports.ordering import AT_FLOOR, check_ordering, ordering_markdown
from irlbench.reports.published import ORDERINGS


def _finals(values: dict[str, list[float]]) -> pd.DataFrame:
    return pd.DataFrame([{"task": "mujoco/state-pusher", "method": m, "seed": i, "success": v}
                         for m, vs in values.items() for i, v in enumerate(vs)])


def test_ordering_verdicts():
    finals = _finals({"env_reward": [0.6, 0.62, 0.58, 0.64, 0.6], "graphirl": [0.7, 0.72, 0.74, 0.76, 0.78],
                      "xirl": [0.1, 0.12, 0.08, 0.14, 0.1], "tcn": [0.12, 0.1, 0.3, 0.0, 0.1]})
    t = check_ordering(finals, "success", ORDERINGS["fig15"]).set_index("claim")
    # graphirl's seeds all lie above env_reward's: ">=" is broken, significantly.
    assert t.loc["env_reward >= graphirl", "verdict"] == "differs"
    assert t.loc["env_reward >= graphirl", "p_value"] < 0.05
    assert t.loc["graphirl > xirl", "verdict"] == "holds"
    assert t.loc["xirl > tcn", "verdict"] == "differs"  # xirl mean 0.108 < tcn 0.124


def test_ties_and_noise_are_not_called_significant():
    finals = _finals({"env_reward": [0.5] * 5, "graphirl": [0.5] * 5, "xirl": [0.5, 0.5, 0.7, 0.5, 0.5],
                      "tcn": [0.5] * 5})
    t = check_ordering(finals, "success", ORDERINGS["fig15"]).set_index("claim")
    assert t.loc["env_reward >= graphirl", "verdict"] == "holds"
    assert t.loc["env_reward >= graphirl", "p_value"] == 1.0
    assert t.loc["graphirl > xirl", "verdict"] == "differs"
    assert t.loc["xirl > tcn", "verdict"] == "holds, not significant"


def test_pairs_at_the_floor_are_not_testable():
    # fig15 at small: nothing is off zero at 40k steps; one lucky seed must not read as "holds" or "differs".
    finals = _finals({"env_reward": [0.0, 0.0, 0.02, 0.0, 0.0], "graphirl": [0.04, 0.0, 0.06, 0.0, 0.02],
                      "xirl": [0.0] * 5, "tcn": [0.3, 0.4, 0.2, 0.3, 0.5]})
    t = check_ordering(finals, "success", ORDERINGS["fig15"]).set_index("claim")
    assert t.loc["env_reward >= graphirl", "verdict"] == AT_FLOOR
    assert t.loc["graphirl > xirl", "verdict"] == AT_FLOOR
    assert 0 < t.loc["graphirl > xirl", "p_value"] < 1  # the test is still run and shown
    assert t.loc["xirl > tcn", "verdict"] == "differs"  # one method off the floor: a real comparison
    low_floor = check_ordering(finals, "success", ORDERINGS["fig15"], floor=0.01).set_index("claim")
    assert low_floor.loc["graphirl > xirl", "verdict"].startswith("holds")


def test_missing_method_and_bad_relation():
    finals = _finals({"env_reward": [0.5, 0.6], "graphirl": [0.4, 0.5]})
    t = check_ordering(finals, "success", ORDERINGS["fig15"]).set_index("claim")
    assert t.loc["graphirl > xirl", "verdict"] == "not measured"
    assert "holds" in t.loc["env_reward >= graphirl", "verdict"]
    assert any("not measured" in line for line in ordering_markdown(t.reset_index(), "success"))
    with pytest.raises(ValueError, match="relation"):
        check_ordering(finals, "success", [("env_reward", "<", "graphirl")])
