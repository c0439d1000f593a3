"""Figure layouts on constructed results: files written, panels laid out as the paper's figures."""

from __future__ import annotations

import numpy as np
import pandas as pd

from reports.figures import curve_figure, demo_count_figure, embodiment_grid_figure


def curves(tasks, methods=("graphirl", "xirl"), seeds=3, n_demos=(10,)) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    rows = [{"task": t, "method": m, "seed": s, "n_demos": n, "step": step, "success": rng.uniform(),
             "score": rng.uniform(), "run_id": f"{t}{m}{s}{n}"}
            for t in tasks for m in methods for s in range(seeds) for n in n_demos for step in (0, 100, 200)]
    return pd.DataFrame(rows)


def test_curve_figure_with_reference_lines(tmp_path):
    paths = curve_figure(curves(["mujoco/state-pusher"]), tmp_path, "small", reference={"graphirl": 0.455})
    assert [p.suffix for p in paths] == [".png", ".pdf"] and all(p.stat().st_size > 1000 for p in paths)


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
