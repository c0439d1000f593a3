"""The check of the paper's method ordering against ours."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from irlbench.reports.ordering import (
    AT_CHANCE,
    AT_FLOOR,
    check_ordering,
    check_trend,
    ordering_markdown,
    trend_markdown,
)
from irlbench.reports.published import ORDERINGS, TRENDS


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
    finals = _finals({"env_reward": [0.5, 0.6, 0.55, 0.65], "graphirl": [0.4, 0.5, 0.45, 0.42]})
    t = check_ordering(finals, "success", ORDERINGS["fig15"]).set_index("claim")
    assert t.loc["graphirl > xirl", "verdict"] == "not measured"
    assert "holds" in t.loc["env_reward >= graphirl", "verdict"]
    assert any("not measured" in line for line in ordering_markdown(t.reset_index(), "success"))
    with pytest.raises(ValueError, match="relation must be one of >, >=, ~"):
        check_ordering(finals, "success", [("env_reward", "<", "graphirl")])


def test_comparable_holds_unless_a_two_sided_test_separates_them():
    finals = _finals({"graphirl": [0.5, 0.6, 0.55, 0.58, 0.52], "xirl": [0.54, 0.5, 0.62, 0.56, 0.5],
                      "tcn": [0.0, 0.02, 0.01, 0.0, 0.03], "lifs": [0.9, 0.95, 0.92, 0.97, 0.91]})
    t = check_ordering(finals, "success", ORDERINGS["fig13"]).set_index("claim")
    assert t.loc["graphirl ~ xirl", "verdict"] == "holds within noise" and t.loc["graphirl ~ xirl", "p_value"] > 0.05
    assert t.loc["graphirl > tcn", "verdict"] == "holds"
    assert t.loc["graphirl > lifs", "verdict"] == "differs"  # lifs far above
    far = _finals({"graphirl": [0.9, 0.92, 0.95, 0.91, 0.93], "xirl": [0.1, 0.12, 0.11, 0.14, 0.1]})
    assert check_ordering(far, "success", [("graphirl", "~", "xirl")]).verdict[0] == "differs"


def test_a_comparison_neither_side_of_which_beats_the_zero_action_policy_is_not_testable():
    # Push at small: the zero-action policy succeeds by chance (the cube starts near the goal) as often as both.
    finals = _finals({"graphirl": [0.08, 0.1, 0.05, 0.12, 0.06], "xirl": [0.02, 0.04, 0.0, 0.03, 0.01]})
    chance = {"mujoco/state-pusher": np.array([0.06, 0.1, 0.04, 0.08, 0.06])}
    without = check_ordering(finals, "success", [("graphirl", ">", "xirl")]).verdict[0]
    assert without == "holds"  # above the absolute floor, and graphirl's seeds all beat xirl's
    t = check_ordering(finals, "success", [("graphirl", ">", "xirl")], chance=chance)
    assert t.verdict[0] == AT_CHANCE and t.p_value[0] < 0.05  # the test is still shown
    tiny = _finals({"graphirl": [0.04, 0.0, 0.06, 0.0, 0.02], "xirl": [0.0] * 5})  # beats an all-zero chance
    assert check_ordering(tiny, "success", [("graphirl", ">", "xirl")],
                          chance={"mujoco/state-pusher": np.zeros(5)}).verdict[0] == AT_FLOOR  # but at the floor
    above = {"mujoco/state-pusher": np.zeros(5)}
    assert check_ordering(finals, "success", [("graphirl", ">", "xirl")], chance=above).verdict[0] == "holds"


def _demo_finals(values: dict[tuple[str, int], list[float]]) -> pd.DataFrame:
    return pd.DataFrame([{"task": "xarm/reach:xarm:standard", "method": m, "n_demos": n, "seed": i, "success": v}
                         for (m, n), vs in values.items() for i, v in enumerate(vs)])


def test_trends_over_demo_counts():
    finals = _demo_finals({("xirl", 256): [0.9, 0.8, 0.85, 0.95, 0.9], ("xirl", 64): [0.5] * 5,
                           ("xirl", 16): [0.1, 0.2, 0.0, 0.1, 0.15],
                           ("graphirl", 256): [1.0, 1.0, 0.95, 1.0, 1.0], ("graphirl", 16): [1.0, 0.95, 1.0, 1.0, 0.9]})
    t = check_trend(finals, "success", TRENDS["fig14"]).set_index("claim")
    assert t.loc["xirl degrades with fewer demos", "verdict"] == "holds"
    assert (t.loc["xirl degrades with fewer demos", "most"], t.loc["xirl degrades with fewer demos", "fewest"]) \
        == (256, 16)
    assert t.loc["graphirl flat with fewer demos", "verdict"] == "holds within noise"
    flipped = _demo_finals({("xirl", 256): [0.1] * 5, ("xirl", 16): [0.5, 0.6, 0.4, 0.5, 0.55],
                            ("graphirl", 256): [1.0] * 5, ("graphirl", 16): [0.1, 0.0, 0.2, 0.1, 0.0]})
    t = check_trend(flipped, "success", TRENDS["fig14"]).set_index("claim")
    assert t.loc["xirl degrades with fewer demos", "verdict"] == "does not hold"
    assert t.loc["graphirl flat with fewer demos", "verdict"] == "does not hold"
    floor = _demo_finals({("xirl", 256): [0.0] * 5, ("xirl", 16): [0.0] * 5})
    assert check_trend(floor, "success", [("xirl", "xarm/reach", "degrades")]).verdict[0] == AT_FLOOR
    chance = _demo_finals({("xirl", 256): [0.5, 0.6, 0.55, 0.5, 0.6], ("xirl", 16): [0.4, 0.45, 0.5, 0.4, 0.45]})
    t = check_trend(chance, "success", [("xirl", "xarm/reach", "degrades")],
                    chance={"xarm/reach:xarm:standard": np.array([0.5, 0.6, 0.55, 0.6, 0.5])})
    assert t.verdict[0] == AT_CHANCE and t.p_value[0] < 0.05  # the most beat the fewest, but not chance
    one = check_trend(_demo_finals({("xirl", 16): [0.5]}), "success", [("xirl", "xarm", "degrades")])
    assert one.verdict[0] == "not measured (one demo count)"
    assert any("256" in line for line in trend_markdown(check_trend(finals, "success", TRENDS["fig14"]), "success"))
    with pytest.raises(ValueError, match="trend must be one of"):
        check_trend(finals, "success", [("xirl", "xarm", "improves")])


def test_a_comparison_whose_seeds_cannot_reach_significance_says_too_few_seeds():
    from irlbench.reports.ordering import smallest_p

    assert smallest_p(1, 1) == 0.5 and smallest_p(3, 3) == pytest.approx(0.05) and smallest_p(5, 5) == 1 / 252
    assert smallest_p(4, 4, two_sided=True) == pytest.approx(2 / 70)
    one = _finals({"env_reward": [0.9], "graphirl": [0.5], "xirl": [0.2], "tcn": [0.0]})  # seed 0 of a grid
    t = check_ordering(one, "success", ORDERINGS["fig15"]).set_index("claim")
    assert t.loc["graphirl > xirl", "verdict"] == "not testable: too few seeds (n = 1 / 1: its test cannot go " \
                                                  "below p = 0.500)"
    three = _finals({"graphirl": [0.7, 0.8, 0.9], "xirl": [0.1, 0.2, 0.3]})  # fully separated, still p = 0.05
    assert check_ordering(three, "success", [("graphirl", ">", "xirl")]).verdict[0].startswith("not testable: too")
    four = _finals({"graphirl": [0.7, 0.8, 0.9, 0.6], "xirl": [0.1, 0.2, 0.3, 0.0]})
    assert check_ordering(four, "success", [("graphirl", ">", "xirl")]).verdict[0] == "holds"  # p = 1/70
    assert check_ordering(four, "success", [("graphirl", "~", "xirl")]).verdict[0] == "differs"  # p = 2/70
    # The floor still comes first: both at zero is not a matter of seeds.
    zero = _finals({"graphirl": [0.0], "xirl": [0.0]})
    assert check_ordering(zero, "success", [("graphirl", ">", "xirl")]).verdict[0] == AT_FLOOR


def test_the_rank_test_is_exact_with_ties_and_never_beats_the_smallest_p():
    """Seeds at 0.00 tie: the normal approximation SciPy falls back to there gave p = 0.110 for 2 seeds against
    2, below the 1/6 no split of 4 seeds can beat; the exact count gives 1/6, and SciPy's exact p without ties."""
    from scipy.stats import mannwhitneyu

    from irlbench.reports.ordering import smallest_p

    tied = _finals({"graphirl": [0.25, 0.27], "xirl": [0.0, 0.0]})
    row = check_ordering(tied, "success", [("graphirl", ">", "xirl")]).iloc[0]
    assert row.p_value == pytest.approx(1 / 6) and row.p_value >= smallest_p(2, 2)
    assert mannwhitneyu([0.25, 0.27], [0.0, 0.0], alternative="greater").pvalue < 0.12  # what it was
    # Five seeds, all at one value each side: fully separated, p = 1/252 one-sided and 2/252 two-sided.
    flat = _finals({"graphirl": [0.4] * 5, "xirl": [0.0] * 5})
    t = check_ordering(flat, "success", [("graphirl", ">", "xirl"), ("graphirl", "~", "xirl")]).set_index("claim")
    assert t.loc["graphirl > xirl", "p_value"] == pytest.approx(1 / 252)
    assert t.loc["graphirl ~ xirl", "p_value"] == pytest.approx(2 / 252) and t.loc["graphirl ~ xirl", "verdict"] == \
        "differs"
    # Partly tied seeds: the count over the 252 splits, by hand.
    x, y = [0.1, 0.3, 0.3, 0.5, 0.2], [0.0, 0.1, 0.0, 0.2, 0.0]
    p = check_ordering(_finals({"graphirl": x, "xirl": y}), "success", [("graphirl", ">", "xirl")]).p_value[0]
    from itertools import combinations

    from scipy.stats import rankdata

    ranks = rankdata(x + y)
    sums = [ranks[list(c)].sum() for c in combinations(range(10), 5)]
    assert p == pytest.approx(np.mean([s >= ranks[:5].sum() - 1e-9 for s in sums])) and p == pytest.approx(5 / 252)
    # Without ties the count is SciPy's exact test.
    rng = np.random.default_rng(0)
    a, b = rng.random(5), rng.random(4)
    p = check_ordering(_finals({"graphirl": list(a), "xirl": list(b)}), "success",
                       [("graphirl", ">", "xirl")], floor=0).p_value[0]
    assert p == pytest.approx(mannwhitneyu(a, b, alternative="greater", method="exact").pvalue)


def test_holm_adjusts_within_a_family_and_skips_tests_not_made():
    from irlbench.reports.ordering import holm

    # Sorted 0.01, 0.03, 0.04 of 3: x3, x2, x1 = 0.03, 0.06, 0.04 -> non-decreasing 0.03, 0.06, 0.06.
    assert np.allclose(holm([0.01, 0.04, 0.03, np.nan]), [0.03, 0.06, 0.06, np.nan], equal_nan=True)
    assert holm([0.6, 0.9]).max() == 1.0 and holm([]).size == 0


def _tasks(values: dict[str, dict[str, list[float]]], variant: str = "standard") -> pd.DataFrame:
    """Runs on embodiments (the keys) of one panel: x/sweep:<embodiment>:<variant>."""
    return pd.DataFrame([{"task": f"x/sweep:{e}:{variant}", "method": m, "seed": i, "success": v}
                         for e, by in values.items() for m, vs in by.items() for i, v in enumerate(vs)])


SEP5 = {"graphirl": [0.5, 0.6, 0.7, 0.8, 0.9], "xirl": [0.0, 0.1, 0.2, 0.3, 0.4]}  # p = 1/252
SEP4 = {"graphirl": [0.6, 0.7, 0.8, 0.9], "xirl": [0.0, 0.1, 0.2, 0.3]}  # p = 1/70 = 0.014


def test_a_claim_over_a_panels_embodiments_is_corrected_as_one_family():
    near = {"graphirl": [0.5, 0.6, 0.7, 0.8, 0.35], "xirl": [0.0, 0.1, 0.2, 0.3, 0.4]}  # p = 2/252 raw
    finals = _tasks({"a": SEP5, "b": SEP5, "c": SEP5, "d": near})
    t = check_ordering(finals, "success", [("graphirl", ">", "xirl")]).set_index("task")
    assert (t.family == 4).all()
    assert t.loc["x/sweep:a:standard", "p_holm"] == pytest.approx(4 / 252)
    assert t.loc["x/sweep:a:standard", "verdict"] == "holds"
    # Step-down: d's own x1 is 2/252, but no adjusted p falls below one before it in the order.
    assert t.loc["x/sweep:d:standard", "p_value"] == pytest.approx(2 / 252)
    assert t.loc["x/sweep:d:standard", "p_holm"] == pytest.approx(4 / 252)
    # One seed out of place on each of 4 embodiments: raw p = 7/252 = 0.028 holds alone, not after Holm's x4.
    lone = {"graphirl": [0.5, 0.6, 0.7, 0.8, 0.15], "xirl": [0.0, 0.1, 0.2, 0.3, 0.4]}
    t = check_ordering(_tasks({e: lone for e in "abcd"}), "success", [("graphirl", ">", "xirl")])
    assert t.p_value.eq(t.p_value[0]).all() and t.p_value[0] == pytest.approx(7 / 252)
    assert np.allclose(t.p_holm, 4 * 7 / 252) and t.verdict.eq("holds, not significant").all()
    alone = check_ordering(_tasks({"a": lone}), "success", [("graphirl", ">", "xirl")])
    assert alone.verdict[0] == "holds" and alone.family[0] == 1  # the same row, tested on its own
    # Holm's last step is at α itself: 3 clear embodiments let the fourth through at its raw p.
    mixed = check_ordering(_tasks({"a": SEP5, "b": SEP5, "c": SEP5, "d": lone}), "success",
                           [("graphirl", ">", "xirl")]).set_index("task")
    assert mixed.loc["x/sweep:d:standard", "p_holm"] == pytest.approx(7 / 252) and mixed.verdict.eq("holds").all()
    # Different claims, and different panels (Standard, Diverse), are separate families of 4.
    both = pd.concat([finals, _tasks({"a": SEP5, "b": SEP5, "c": SEP5, "d": near}, "diverse")])
    two = check_ordering(both, "success", [("graphirl", ">", "xirl"), ("graphirl", "~", "xirl")])
    assert len(two) == 16 and (two.family == 4).all()
    comparable = two[two.claim == "graphirl ~ xirl"]
    assert np.allclose(comparable.p_holm, 8 / 252) and comparable.verdict.eq("differs").all()  # 0.032, testable
    lines = ordering_markdown(two, "success")
    assert "p (Holm)" in lines[0] and any("(of 4)" in line for line in lines)


def test_the_panel_is_the_task_without_its_embodiment():
    from irlbench.reports.ordering import panel

    assert panel("xmagical/sweep-to-top:gripper:diverse") == "xmagical/sweep-to-top:diverse"
    assert panel("xarm/reach:xarm:standard") == "xarm/reach:standard" and panel("xarm/reach") == "xarm/reach"


def test_four_seeds_on_four_embodiments_cannot_pass_holm_and_say_so():
    t = check_ordering(_tasks({k: SEP4 for k in "abcd"}), "success", [("graphirl", ">", "xirl")])
    assert t.verdict[0] == ("not testable: too few seeds (n = 4 / 4: its test cannot go below p = 0.014; "
                            "Holm over 4 embodiments needs p < 0.0125)")
    assert check_ordering(_tasks({k: SEP4 for k in "abc"}), "success",
                          [("graphirl", ">", "xirl")]).verdict.eq("holds").all()  # 3 x 1/70 = 0.043
    # A trend on two embodiments of a panel is a family of two too.
    rows = [{"task": t, "method": "xirl", "n_demos": n, "seed": i, "success": v}
            for t in ("xarm/reach:a:standard", "xarm/reach:b:standard")
            for n, vs in ((256, [0.9, 0.8, 0.85, 0.95, 0.9]), (16, [0.1, 0.2, 0.0, 0.1, 0.15]))
            for i, v in enumerate(vs)]
    tr = check_trend(pd.DataFrame(rows), "success", [("xirl", "xarm/reach", "degrades")])
    assert (tr.family == 2).all() and tr.p_holm[0] == pytest.approx(2 / 252) and tr.verdict.eq("holds").all()
