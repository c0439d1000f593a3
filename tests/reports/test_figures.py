"""Figure layouts on constructed results: files written, panels laid out as the paper's figures."""

from __future__ import annotations

import numpy as np
import pandas as pd
from irlbench.reports.figures import curve_figure, demo_count_figure, embodiment_grid_figure


def curves(tasks, methods=("graphirl", "xirl"), seeds=3, n_demos=(10,)) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = [{"task": t, "method": m, "seed": s, "n_demos": n, "step": step, "success": rng.uniform(),
             "score": rng.uniform(), "run_id": f"{t}{m}{s}{n}"}
            for t in tasks for m in methods for s in range(seeds) for n in n_demos for step in (0, 100, 200)]
    return pd.DataFrame(rows)


def test_curve_figure_with_reference_lines(tmp_path):
    paths = curve_figure(curves(["mujoco/state-pusher"]), tmp_path, "small", reference={"graphirl": 0.455})
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 1000 for p in paths)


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


def test_demo_count_figure(tmp_path):
    c = curves(["xarm/reach", "xarm/push"], n_demos=(16, 32, 64, 128))
    finals = c[c.step == 200]
    paths = demo_count_figure(finals, tmp_path, "small")
    assert paths[0].name == "demo_count.png" and paths[0].stat().st_size > 1000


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
