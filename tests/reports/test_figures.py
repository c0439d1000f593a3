"""Figure layouts on constructed results: what is drawn (lines, labels, panels) as the paper's figures, and the
files written."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from irlbench.reports.figures import curve_figure, demo_count_figure, embodiment_grid_figure, reward_curve_figure


def curves(tasks, methods=("graphirl", "xirl"), seeds=3, n_demos=(10,)) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = [{"task": t, "method": m, "seed": s, "n_demos": n, "step": step, "success": rng.uniform(),
             "score": rng.uniform(), "run_id": f"{t}{m}{s}{n}"}
            for t in tasks for m in methods for s in range(seeds) for n in n_demos for step in (0, 100, 200)]
    return pd.DataFrame(rows)


def _drawn(monkeypatch) -> list:
    """The figures saved next (``matplotlib`` Figure objects, kept open for inspection)."""
    import irlbench.reports.figures as figures

    seen: list = []
    real = figures.save_figure
    monkeypatch.setattr(figures, "save_figure",
                        lambda fig, folder, stem: (seen.append(fig), real(fig, folder, stem))[1])
    return seen


def test_curve_figure_draws_each_methods_mean_and_the_papers_number(tmp_path, monkeypatch):
    seen = _drawn(monkeypatch)
    c = curves(["mujoco/state-pusher"])
    paths = curve_figure(c, tmp_path, "small", reference={"graphirl": 0.455})
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 1000 for p in paths)
    ax = seen[-1].axes[0]
    means = {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}
    assert set(means) == {"graphirl (n=3)", "xirl (n=3)"}
    g = c[c.method == "graphirl"].groupby("step").success.mean()
    assert list(means["graphirl (n=3)"].get_xdata()) == [0, 100, 200]
    assert np.allclose(means["graphirl (n=3)"].get_ydata(), g.to_numpy())
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and np.allclose(dashed[0].get_ydata(), 0.455)  # the paper's final number
    assert ax.get_xlabel() == "env steps" and ax.get_ylabel() == "success" and ax.get_title() == "mujoco/state-pusher"


def test_reward_curve_figure_draws_the_records_arrays_one_panel_per_episode(tmp_path, monkeypatch):
    seen = _drawn(monkeypatch)
    eps = [{"label": "success 1 (expert, seed 1000)", "success": True, "rewards": [0.0, 0.5, 1.0]},
           {"label": "success 2 (expert, seed 1001)", "success": True, "rewards": [0.1, 0.2]},
           {"label": "failure (expert slowed ×0.2, seed 1000)", "success": False, "rewards": [0.0, -0.1, -0.2, -0.3]}]
    other = [{**e, "rewards": [2 * r for r in e["rewards"]]} for e in eps]
    paths = reward_curve_figure({"graphirl": eps, "xirl": other}, tmp_path, stem="reward_curves_t", title="t")
    assert [p.name for p in paths] == ["reward_curves_t.png", "reward_curves_t.pdf"]
    axes = seen[-1].axes
    assert [ax.get_title() for ax in axes] == [e["label"] for e in eps]
    for ax, e in zip(axes, eps):
        lines = {line.get_label(): line for line in ax.get_lines()}
        assert set(lines) == {"graphirl", "xirl"} and ax.get_ylabel() == "learned reward"
        assert list(lines["graphirl"].get_xdata()) == list(range(1, len(e["rewards"]) + 1))
        assert np.allclose(lines["xirl"].get_ydata(), 2 * np.asarray(e["rewards"]))
        assert lines["graphirl"].get_color() == "tab:red"  # the methods' fixed colours


def test_the_same_figure_drawn_again_is_the_same_file(tmp_path):
    # A regenerated report's diff then shows only the figures whose data changed.
    first = [p.read_bytes() for p in curve_figure(curves(["toy/reach"]), tmp_path, "small")]
    again = [p.read_bytes() for p in curve_figure(curves(["toy/reach"]), tmp_path, "small")]
    assert first == again


def test_embodiment_grid_rows_are_variants_columns_embodiments(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    shapes = []
    real = plt.subplots
    monkeypatch.setattr(plt, "subplots", lambda r, c, **k: (shapes.append((r, c)), real(r, c, **k))[1])
    tasks = [f"xmagical/sweep-to-top:{e}:{v}" for v in ("diverse", "standard")
             for e in ("gripper", "shortstick", "mediumstick", "longstick")]
    embodiment_grid_figure(curves(tasks), tmp_path, "smoke")
    assert shapes == [(2, 4)]
    assert (tmp_path / "embodiment_grid.png").exists()


def test_demo_count_figure_puts_each_demo_count_on_the_x_axis(tmp_path, monkeypatch):
    seen = _drawn(monkeypatch)
    c = curves(["xarm/reach", "xarm/push"], n_demos=(16, 32, 64, 128))
    finals = c[c.step == 200]
    paths = demo_count_figure(finals, tmp_path, "small")
    assert paths[0].name == "demo_count.png" and paths[0].stat().st_size > 1000
    ax = seen[-1].axes[0]
    lines = {bars.get_label(): bars.lines[0] for bars in ax.containers}  # errorbar: mean line and CI bars
    assert set(lines) == {"graphirl (n=3)", "xirl (n=3)"}
    assert list(lines["xirl (n=3)"].get_xdata()) == [16, 32, 64, 128]
    g = finals[(finals.task == ax.get_title()) & (finals.method == "xirl")].groupby("n_demos").success.mean()
    assert np.allclose(lines["xirl (n=3)"].get_ydata(), g.to_numpy())
    assert ax.get_xlabel() == "number of demonstrations" and ax.get_ylabel() == "final success"


def _titles(monkeypatch):
    """The panel titles of the next figure saved, in reading order (rows, then columns)."""
    import irlbench.reports.figures as figures

    seen: list[list[str]] = []
    real = figures.save_figure
    monkeypatch.setattr(figures, "save_figure",
                        lambda fig, folder, stem: (seen.append([ax.get_title() for ax in fig.axes]),
                                                   real(fig, folder, stem))[1])
    return seen


def test_panels_follow_the_protocols_task_order_not_the_alphabet(tmp_path, monkeypatch):
    seen = _titles(monkeypatch)
    tasks = [f"xmagical/sweep-to-top:{e}:{v}" for v in ("standard", "diverse")
             for e in ("gripper", "shortstick", "mediumstick", "longstick")]
    embodiment_grid_figure(curves(tasks[::-1]), tmp_path, "smoke", order=tasks)
    assert seen[-1][:4] == [f"standard — {e}" for e in ("gripper", "shortstick", "mediumstick", "longstick")]
    c = curves(["xarm/peg-in-box:xarm:standard", "xarm/push:xarm:standard", "xarm/reach:xarm:standard"],
               n_demos=(16, 32))
    demo_count_figure(c[c.step == 200], tmp_path, "small", order=["xarm/reach", "xarm/push", "xarm/peg-in-box"])
    assert [t.split(":")[0] for t in seen[-1]] == ["xarm/reach", "xarm/push", "xarm/peg-in-box"]
    demo_count_figure(c[c.step == 200], tmp_path, "small")  # no order given: alphabetical
    assert [t.split(":")[0] for t in seen[-1]] == ["xarm/peg-in-box", "xarm/push", "xarm/reach"]


def test_legends_list_the_reference_first_then_the_methods_in_a_fixed_order(tmp_path, monkeypatch):
    import irlbench.reports.figures as figures

    legends = []
    real = figures.save_figure
    monkeypatch.setattr(figures, "save_figure", lambda fig, folder, stem: (
        legends.append([t.get_text() for t in fig.axes[0].get_legend().get_texts()]), real(fig, folder, stem))[1])
    curve_figure(curves(["mujoco/state-pusher"], methods=("xirl", "lifs", "env_reward", "graphirl")), tmp_path, "s")
    assert [t.split()[0] for t in legends[-1]] == ["env_reward", "graphirl", "xirl", "lifs"]


def test_error_bars_and_bands_are_the_tables_interval_range_below_five_seeds(tmp_path, monkeypatch):
    # Below MIN_RUNS seeds the tables print the range [min, max], not a "95% CI"; the figures must draw the same
    # interval and say so in the title, or a 3-seed error bar reads as a confidence interval it is not.
    from irlbench.reports.stats import MIN_RUNS, bootstrap_ci

    seen = _drawn(monkeypatch)
    for seeds in (MIN_RUNS - 1, MIN_RUNS):  # 4 seeds: their bootstrap is strictly inside their range
        c = curves(["xarm/reach"], methods=("xirl",), seeds=seeds, n_demos=(16, 64))
        finals = c[c.step == 200]
        demo_count_figure(finals, tmp_path, "small")
        bars = seen[-1].axes[0].containers[0].lines[2][0].get_segments()  # one vertical [lo, hi] segment per count
        for (x0, lo), (_, hi) in bars:
            v = finals[finals.n_demos == x0].success.to_numpy()
            want = (v.min(), v.max()) if seeds < MIN_RUNS else bootstrap_ci(v)
            assert (lo, hi) == pytest.approx(want)
        if seeds == MIN_RUNS:
            assert any(hi - lo < np.ptp(finals[finals.n_demos == x0].success) - 1e-9 for (x0, lo), (_, hi) in bars)
        title = seen[-1].texts[0].get_text()
        assert "range [min, max] where n < 5" in title and "95% bootstrap CI where n >= 5" in title
    c = curves(["toy/reach"], methods=("xirl",), seeds=MIN_RUNS - 1)
    curve_figure(c, tmp_path, "small")
    band = seen[-1].axes[0].collections[0].get_paths()[0].vertices[:, 1]
    per_step = c.groupby("step").success
    assert np.isclose(band.max(), per_step.max().max()) and np.isclose(band.min(), per_step.min().min())
    assert "range [min, max] where n < 5" in seen[-1].texts[0].get_text()
