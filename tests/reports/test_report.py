"""The markdown report of a protocol: numbers with profile and seeds, the paper's ordering, reused runs."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.reports.report import make_report
from tests.protocols.test_protocol import TOY, write

BLOCKED = ("irlbench.methods", "irlbench.tasks.xarm", "irlbench.tasks.xmagical", "irlbench.tasks.pusher",
           "irlbench.tasks.mujoco", "torch", "mujoco", "pymunk", "stable_baselines3")
"""What builds envs or fits models: a report must be drawn without any of it. gymnasium's registry is allowed:
``import irlbench.tasks`` registers the task ids with it by string entry points, which builds no env."""

REPORT_WITHOUT_ENVS_OR_MODELS = """
import sys

BLOCKED = {blocked!r}


def blocked(name):
    return any(name == b or name.startswith(b + ".") for b in BLOCKED)


class Refuse:
    def find_spec(self, name, path=None, target=None):
        if blocked(name):
            raise ImportError(name + " is blocked: a report is drawn from records only")
        return None


sys.meta_path.insert(0, Refuse())
from irlbench.cli import main

rc = main(["report", {proto!r}, "--profile", "smoke", "--out", {out!r}])
print("imported:", sorted(m for m in sys.modules if blocked(m)))
sys.exit(rc)
"""


def test_report_of_a_toy_protocol(tmp_path):
    out = tmp_path / "out"
    run_protocol(load_protocol(write(tmp_path, TOY)), "smoke", out, SerialExecutor())
    # A second protocol that reuses the first one's env_reward runs and is checked against fig15's ordering.
    other = TOY.replace('name = "toy"', 'name = "toy-fig15"\npublished = "fig15"')
    proto = load_protocol(write(tmp_path, other))
    summary = run_protocol(proto, "smoke", out, SerialExecutor())
    assert summary.reused == 4  # both methods' runs are the same computation as toy's
    path = make_report(proto, "smoke", out)
    text = path.read_text()
    assert "4 of 4 runs finished" in text and "4 runs reused from protocol `toy`" in text
    assert "## The paper's ordering of methods" in text
    assert "| toy/reach:point:standard | env_reward >= graphirl |" in text
    assert "| toy/reach:point:standard | graphirl > xirl |" in text and "not measured" in text
    assert "Profile `smoke` scales budgets down: 2 seeds" in text
    # Two seeds: the final table gives their range, says so, and gives no IQM.
    assert "| success mean [interval] | interval | success IQM [95% CI] |" in text
    finals = text.split("## Final success")[1].split("\n\n")[2]
    assert finals.count("| range (n < 5) | IQM needs >= 5 runs (n = 2) |") == 2 and "95% CI]" not in finals.split(
        "\n", 2)[2]
    records = [json.loads(f.read_text()) for f in (path.parent / "runs").glob("*.json")]
    run_s = sum(r["timings"]["total_s"] - r["timings"]["model_s"] for r in records)
    fits = {r["reward_model"]["fit_key"]: r["reward_model"]["fit_seconds"] for r in records}
    assert len(fits) == 2 and fits[records[0]["reward_model"]["fit_key"]] >= 0  # env_reward's and graphirl's fit
    assert (f"Compute: {(run_s + sum(fits.values())) / 3600:.2f} core-hours: {run_s / 3600:.2f} for these 4 runs "
            f"(RL and evaluation) and {sum(fits.values()) / 3600:.2f} for their 2 reward fits") in text
    frame = pd.read_parquet(path.parent / "results.parquet")
    assert set(frame.reused_from) == {"toy"} and set(frame.method) == {"env_reward", "graphirl"}
    for name in ("success_vs_steps.png", "success_vs_steps.pdf"):
        assert (path.parent / name).stat().st_size > 0
    # A drawing the report no longer shows (an earlier version's task or metric) is removed when it is redrawn;
    # the report's own figures and everything that is not a drawing stay.
    for name in ("reward_curves_toy-gone.png", "reward_curves_toy-gone.pdf", "score_vs_steps.png", "notes.txt"):
        (path.parent / name).write_bytes(b"old")
    make_report(proto, "smoke", out)
    left = {f.name for f in path.parent.iterdir() if f.is_file()}
    assert {"success_vs_steps.png", "success_vs_steps.pdf", "reward_curves.png", "notes.txt"} <= left
    assert not left & {"reward_curves_toy-gone.png", "reward_curves_toy-gone.pdf", "score_vs_steps.png"}
    # What each method is, from the protocol record: the preset's name and why.
    assert "- `env_reward`, `graphirl`: `paper` — the paper's settings" in text
    # The toy task logs its distance to the goal: the report shows it as a secondary measure.
    assert "## Secondary measures (not the paper's metric)" in text and "`final_distance`" in text
    assert "final_distance" in frame and frame.final_distance.notna().all()
    # The chance level: a zero-action policy on the same evaluation episodes, one per seed.
    assert "## Zero-action reference" in text
    assert "| toy/reach:point:standard | 2 | 0.00 [0.00, 0.00] |" in text
    zero = [json.loads(p.read_text()) for p in (path.parent / "measurements" / "zero_action").glob("*.json")]
    assert sorted(r["spec"]["params"]["seed"] for r in zero) == [0, 1]  # one record per task and seed


def test_a_report_is_drawn_from_records_with_no_env_and_no_method_code_importable(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    out = tmp_path / "out"
    proto_path = write(tmp_path, TOY)
    run_protocol(load_protocol(proto_path), "smoke", out, SerialExecutor())
    (out / "cache").rename(tmp_path / "elsewhere")  # no model to load either
    script = REPORT_WITHOUT_ENVS_OR_MODELS.format(blocked=BLOCKED, proto=str(proto_path), out=str(out))
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, cwd=root, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "imported: []" in done.stdout and "report written to" in done.stdout
    text = (out / "toy" / "smoke" / "report.md").read_text()
    assert "## Zero-action reference" in text and "## Offline reward check" in text
    assert "![reward curves, toy/reach:point:standard](reward_curves.png)" in text  # drawn from the record


def test_an_old_protocol_record_names_the_command_that_writes_the_new_one(tmp_path):
    out = tmp_path / "out"
    run_protocol(load_protocol(write(tmp_path, TOY)), "smoke", out, SerialExecutor(), measure=())
    record = out / "toy" / "smoke" / "protocol.json"
    old = {k: v for k, v in json.loads(record.read_text()).items() if k in ("name", "version", "fingerprint")}
    record.write_text(json.dumps(old))
    from irlbench.tasks.errors import ConfigError

    with pytest.raises(ConfigError, match=r"predates the report's protocol record.*`irlbench run toy --profile smoke "
                                          r"--out .*` writes it"):
        make_report("toy", "smoke", out)


def test_secondary_measures_count_only_the_runs_that_recorded_them():
    import numpy as np

    from irlbench.reports.report import secondary_markdown

    rows = [{"task": "t", "method": m, "n_demos": 0, "seed": s, "success": 0.0,
             "success_15": np.nan if s == 0 else v, "final_distance": 0.3 - v / 10}
            for m, v in (("env_reward", 0.9), ("graphirl", 0.5), ("xirl", 0.1)) for s in range(5)]
    rows += [{"task": "t", "method": "lifs", "n_demos": 0, "seed": s, "success": 0.0} for s in range(3)]  # older
    finals = pd.DataFrame(rows)
    cells = list(finals.groupby(["task", "method", "n_demos"]))
    text = "\n".join(secondary_markdown(finals, cells, "small", [("graphirl", ">", "xirl")]))
    line = next(x for x in text.splitlines() if x.startswith("| t | graphirl |"))
    assert line == "| t | graphirl | - | 0.25 [0.25, 0.25] (5) | 0.50 [0.50, 0.50] (4, range) |"
    assert "| t | lifs |" not in text  # its runs predate the measures: no row of dashes
    assert "| t | graphirl > xirl | 0.500 vs 0.100 | 4 / 4 |" in text  # the run without success_15 is left out
    assert secondary_markdown(finals.drop(columns=["success_15", "final_distance"]), cells, "small", None) == []


def test_a_report_over_two_tasks_checks_each_tasks_models_on_that_task(tmp_path):
    out = tmp_path / "out"
    text = TOY.replace('name = "toy"', 'name = "toy-two"').replace(
        'tasks = ["toy/reach"]', 'tasks = ["toy/reach:slow", "toy/reach:point"]').replace(
        'demonstrator = "scripted"', 'demonstrator = "scripted"\nfractions = [0.5, 1.0]').replace(
        'methods = ["env_reward", "graphirl"]', 'methods = ["graphirl", "env_reward"]')
    proto = load_protocol(write(tmp_path, text))
    run_protocol(proto, "smoke", out, SerialExecutor())
    report = make_report(proto, "smoke", out).read_text()
    # The final table follows the protocol's order of tasks and methods (as the paper's figures do).
    rows = [line.split(" | ")[:3] for line in report.split("## Final success")[1].split("\n\n")[2].splitlines()[2:]]
    assert rows == [["| toy/reach:slow:standard", "graphirl", "3"], ["| toy/reach:slow:standard", "graphirl", "6"],
                    ["| toy/reach:slow:standard", "env_reward", "-"], ["| toy/reach:point:standard", "graphirl", "3"],
                    ["| toy/reach:point:standard", "graphirl", "6"], ["| toy/reach:point:standard", "env_reward", "-"]]
    for task in ("toy/reach:point:standard", "toy/reach:slow:standard"):
        slug = task.replace("/", "-").replace(":", "-")
        for n in (3, 6):  # one offline check per fitted reward: each task and demo count
            assert f"| {task} | graphirl | {n} | scripted |" in report
        assert f"![reward curves, {task}](reward_curves_{slug}.png)" in report
        assert (out / "toy-two" / "smoke" / f"reward_curves_{slug}.pdf").stat().st_size > 0


def test_compute_hours_count_each_fit_once_and_not_inside_the_runs():
    from types import SimpleNamespace as NS

    from irlbench.reports.report import compute_hours

    def run(total, model, fit_key, fit_seconds=None):
        rm = {"fit_key": fit_key} | ({"fit_seconds": fit_seconds} if fit_seconds is not None else {})
        return NS(timings={"total_s": total, "model_s": model}, reward_model=rm)

    results = [run(3600, 0.5, "a", 7200), run(3600, 0.5, "a", 7200),  # two seeds load the same staged fit
               run(3600 + 1800, 1800, "b", 1800),  # a run that fitted its model itself: not counted twice
               run(3600, 0.0, "c")]  # an old record without a fit time
    runs_h, fits_h, n_fits, untimed = compute_hours(results)
    assert runs_h == pytest.approx(4 - 1 / 3600)
    assert fits_h == pytest.approx(2.5) and n_fits == 3 and untimed == 1


def test_speed_summary_quotes_the_recorded_speeds_and_says_when_there_are_none():
    from types import SimpleNamespace as NS

    from irlbench.reports.report import speed_summary

    old = [NS(timings={"total_s": 1.0}, reward_model={"fit_key": "a"})]
    assert "not recorded" in speed_summary(old)
    new = [NS(timings={"total_s": 1.0, "speed_ref": s}, reward_model={"fit_key": k, "fit_speed_ref": 300.0})
           for s, k in ((100.0, "a"), (200.0, "a"), (250.0, "b"))]
    line = speed_summary(new + old)
    assert "median 250 reference updates/s (range 100–300" in line  # runs 100, 200, 250 and two fits at 300
    assert "3 runs and 2 fits recorded it, 1 runs did not" in line


def test_notes_hours_scales_each_job_by_the_speed_it_recorded_and_counts_a_fit_once():
    from types import SimpleNamespace as NS

    from irlbench.reports.report import notes_hours, speed_summary

    results = [NS(timings={"total_s": 3600.0 + 600, "model_s": 600.0, "speed_ref": 100.0},  # fitted its own model
                  reward_model={"fit_key": "a", "fit_seconds": 1800.0, "fit_speed_ref": 200.0}),
               NS(timings={"total_s": 3600.0, "speed_ref": 300.0},
                  reward_model={"fit_key": "a", "fit_seconds": 1800.0, "fit_speed_ref": 200.0}),
               NS(timings={"total_s": 3600.0}, reward_model={"fit_key": "b", "fit_seconds": 900.0}),  # no speeds
               NS(timings={"total_s": 0.0, "speed_ref": 100.0},  # env_reward: an empty fit records no speed
                  reward_model={"fit_key": "c", "fit_seconds": 4e-6})]
    hours, missing = notes_hours(results, notes_speed=400.0)
    assert hours == pytest.approx(100 / 400 + 300 / 400 + 0.5 * 200 / 400)
    assert missing == 2  # the third run and its fit
    line = speed_summary(results, {"notes_reference_speed": 400.0, "notes_sac_steps_per_s": 90.0})
    assert "environment notes' speed (400 reference updates/s" in line and "about 1.25 core-hours, 0.6 h" in line
    assert "2 runs or fits without a recorded speed left out" in line
    assert "notes' speed" not in speed_summary(results)


def test_read_calibration_none_when_absent_and_a_clear_error_when_malformed(tmp_path):
    from irlbench.protocols.speed import read_calibration

    path = tmp_path / "speed.json"
    assert read_calibration(path) is None
    for bad in ("{not json", '{"ratio": 5}', '{"notes_reference_speed": -3}'):
        path.write_text(bad)
        with pytest.raises(ValueError, match="irlbench speed --write"):
            read_calibration(path)
    path.write_text('{"notes_reference_speed": 540.0}')
    assert read_calibration(path)["notes_reference_speed"] == 540.0


def test_the_committed_calibration_is_readable():
    from irlbench.protocols.speed import read_calibration
    from irlbench.reports.report import CALIBRATION

    cal = read_calibration(CALIBRATION)  # the file the reports scale their hours by
    assert cal is not None and cal["notes_reference_speed"] > 0 and len(cal["rounds"]) >= 3


def test_sac_speed_and_calibrate_measure_positive_rates_and_leave_the_caller_alone():
    import torch

    from irlbench.protocols.speed import calibrate

    threads = torch.get_num_threads()
    torch.manual_seed(3)
    expected = torch.rand(3)
    torch.manual_seed(3)
    lines = []
    cal = calibrate(rounds=1, sac_steps=5, progress=lines.append)
    assert cal["ratio"] > 0 and cal["notes_reference_speed"] == pytest.approx(90.0 * cal["ratio"])
    assert len(lines) == 1 and "[round 1/1]" in lines[0]
    assert torch.equal(torch.rand(3), expected) and torch.get_num_threads() == threads


def test_reference_speed_leaves_the_callers_random_stream_and_threads_alone():
    import torch

    from irlbench.protocols.speed import reference_speed

    threads = torch.get_num_threads()
    torch.manual_seed(3)
    expected = torch.rand(3)
    torch.manual_seed(3)
    assert reference_speed(seconds=0.03) > 0
    assert torch.equal(torch.rand(3), expected) and torch.get_num_threads() == threads


def test_the_aggregate_pools_every_cell_of_a_method_with_a_stratified_interval():
    import pandas as pd

    from irlbench.reports.report import aggregate_markdown

    finals = pd.DataFrame({"method": ["g"] * 10 + ["x"] * 5, "task": ["a"] * 5 + ["b"] * 5 + ["a"] * 5,
                           "n_demos": [4] * 15, "success": [1.0] * 5 + [0.0] * 5 + [0.5] * 5})
    lines = aggregate_markdown(finals, "success", "small", ["g", "x"])
    row = next(line for line in lines if line.startswith("| g |"))
    assert row.startswith("| g | 2 | 10 | 0.50 [") and not any(line.startswith("| x |") for line in lines)
    lo, hi = (float(v) for v in row.split("[")[1].rstrip("] |").split(","))
    assert lo == hi == 0.5  # within-cell resampling of constant cells: the pooled IQM cannot move
    few = aggregate_markdown(finals.iloc[[0, 1, 5]], "success", "small", ["g"])
    assert "IQM needs >= 5 runs (n = 3 over 2 groups)" in "\n".join(few)


def test_the_report_names_every_set_of_package_versions_its_runs_were_made_with():
    from types import SimpleNamespace

    from irlbench.reports.report import versions_markdown

    old = {"torch": "2.13.0", "mujoco": "4.1.0"}
    new = {"torch": "2.13.0", "mujoco": "4.2.0", "pymunk": "7.4.0"}
    runs = [SimpleNamespace(versions=v) for v in (new, new, old)]
    assert versions_markdown(runs[:2]) == [f"Versions (all 2 runs): `{json.dumps(new)}`"]
    lines = versions_markdown(runs)
    assert "differ" in lines[0] and '`{"torch": "2.13.0"}`' in lines[0]
    assert lines[1:] == ['- 2 run(s): `{"mujoco": "4.2.0", "pymunk": "7.4.0"}`', '- 1 run(s): `{"mujoco": "4.1.0"}`']
