"""irlbench reward-check: a front on the runner (a protocol in memory, the fits and the reward_check
measurement), its profiles, its summary from records, the model cache it shares, the CLI, and its errors."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from irlbench.cli import main
from irlbench.protocols.measure import alignment_tau, reward_time_tau
from irlbench.protocols.records import iter_measurements
from irlbench.reports.reward_check import PROFILES, VISION, CheckProfile, parse_overrides, reward_check
from irlbench.tasks.errors import ConfigError, UnknownNameError
from tests.toy_task import ToyReachTask

TINY = CheckProfile("smoke", train_demos=6, heldout_demos=3, image_size=16, rollouts=2, presets={"xirl": "cpu"},
                    fit={"graphirl": {"iterations": 30}, "xirl": {"iterations": 5}})
"""A profile small enough for tests; its name is the protocol profile it runs at."""
SMALL_NETS = {"graphirl": {"embedding_size": 8, "num_frames": 8}, "xirl": {"num_frames": 6, "batch_size": 2}}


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


def test_profiles_scale_budgets_only_and_are_a_valid_protocol():
    from irlbench.protocols.measure import reward_check_protocol

    assert set(PROFILES) == {"smoke", "small", "paper"}
    assert PROFILES["paper"].fit == {} and PROFILES["paper"].presets == {}  # the paper's own settings
    assert [PROFILES[p].train_demos for p in ("smoke", "small", "paper")] == [16, 64, "full"]
    assert [PROFILES[p].heldout_demos for p in ("smoke", "small", "paper")] == [8, 16, 16]
    assert [PROFILES[p].image_size for p in ("smoke", "small", "paper")] == [32, 64, 112]
    assert [PROFILES[p].rollouts for p in ("smoke", "small", "paper")] == [4, 8, 16]
    for name in ("smoke", "small"):
        assert {m: PROFILES[name].presets[m] for m in VISION} == {m: "cpu" for m in VISION}
    for name, prof in PROFILES.items():  # parse_protocol refuses a profile fit table that is not budgets only
        plan = reward_check_protocol(["env_reward", "graphirl", "xirl", "tcn", "lifs"], "xarm/reach", name,
                                     prof.budgets())
        runs = {r.method: r for r in plan.protocol.expand(name)}
        assert runs["xirl"].preset == ("paper" if name == "paper" else "cpu")
        assert dict(runs["xirl"].method_config)["image_size"] == prof.image_size
        assert plan.frame_methods == {"xirl", "tcn", "lifs"} and len(plan.views) == 1  # the first camera
    smoke = {r.method: dict(r.method_config) for r in reward_check_protocol(
        ["graphirl", "xirl"], "xarm/reach", "smoke", PROFILES["smoke"].budgets()).protocol.expand("smoke")}
    assert smoke["graphirl"]["iterations"] == 2000 and smoke["xirl"]["iterations"] == 300
    assert smoke["xirl"]["encoder"] == "small_cnn" and smoke["xirl"]["learning_rate"] == 1e-4


@pytest.fixture(scope="module")
def checked(tmp_path_factory):
    out = tmp_path_factory.mktemp("check")
    lines: list[str] = []
    result = reward_check(["env_reward", "graphirl", "xirl"], "toy/reach", TINY, out=out, overrides=SMALL_NETS,
                          progress=lines.append)
    return out, result, lines


def test_check_writes_summary_and_figure_from_its_records(checked):
    out, result, lines = checked
    assert [r["method"] for r in result.rows] == ["env_reward", "graphirl", "xirl"]
    assert result.folder == out / "reward-check" / "toy_reach_point_standard" / "scripted" / "smoke"
    for name in ("summary.json", "summary.md", "reward_curves.png", "reward_curves.pdf", "protocol.json"):
        assert (result.folder / name).stat().st_size > 0, name
    doc = json.loads((result.folder / "summary.json").read_text())
    assert doc["views"] == ["top"] and doc["successes"] == 2 and doc["failures"] == 2 and doc["train_demos"] == 6
    rows = {r["method"]: r for r in doc["rows"]}
    assert rows["env_reward"]["tau_demos_mean"] > 0.9 and rows["env_reward"]["gap"] > 0  # the env's own reward
    assert rows["xirl"]["encoder_init"] == "random" and rows["xirl"]["config"]["image_size"] == 16
    assert rows["xirl"]["preset"] == "cpu" and rows["xirl"]["config"]["encoder"] == "small_cnn"
    assert len(rows["graphirl"]["tau_demos"]) == 3 and 0 <= rows["graphirl"]["separation"] <= 1
    records = {r.spec["labels"]["method"]: r for r in iter_measurements(result.folder, "reward_check")}
    assert set(records) == {"env_reward", "graphirl", "xirl"}
    for m, rec in records.items():  # the summary is the records' numbers
        assert rows[m]["tau_demos"] == rec.values["tau_demos"] and rows[m]["measurement"] == rec.id
        assert [e["label"].split(" (")[0] for e in rec.values["episodes"]] == [
            "held-out scripted demo", "expert success", "expert success", "failure: expert slowed ×0.2"]
    assert "| xirl |" in (result.folder / "summary.md").read_text()
    assert any(line.startswith("[fit 3/3] fit xirl (cpu)") for line in lines)
    assert any(line.startswith("[measure 3/3] reward_check") for line in lines)


def test_the_front_gives_the_numbers_the_measurement_functions_give(checked):
    from irlbench.methods.fitting import FitSpec, fit_or_load
    from irlbench.protocols.measure import heldout_demos, reward_measures, rollouts

    out, result, _ = checked
    rec = next(r for r in iter_measurements(result.folder, "reward_check") if r.spec["labels"]["method"] == "xirl")
    model = fit_or_load(FitSpec.from_json(rec.spec["fit"]), out / "cache")
    held = heldout_demos("toy/reach:point:standard", "scripted", 3, ("top",), 16, out / "cache")
    successes, failures = rollouts("toy/reach:point:standard", 2, ("top",), 16)
    direct = reward_measures(model, held, successes, failures)
    row = next(r for r in result.rows if r["method"] == "xirl")
    for key, value in direct.items():
        assert row[key] == pytest.approx(value, nan_ok=True), key


def test_a_second_check_reuses_the_model_cache_and_the_record(checked):
    out, result, _ = checked
    lines: list[str] = []
    again = reward_check(["xirl"], "toy/reach", TINY, out=out, overrides={"xirl": SMALL_NETS["xirl"]},
                         progress=lines.append)
    assert lines == []  # fitted and measured already: nothing runs
    assert again.rows[0]["tau_demos"] == result.rows[2]["tau_demos"]


def test_a_saved_model_can_be_checked_instead_of_fitted(checked, tmp_path):
    _, first, _ = checked
    folder = first.rows[1]["model"]
    result = reward_check(["graphirl"], "toy/reach", TINY, out=tmp_path, model_dirs={"graphirl": folder},
                          overrides={"graphirl": SMALL_NETS["graphirl"]})
    assert result.rows[0]["tau_demos"] == first.rows[1]["tau_demos"] and result.rows[0]["model"] == folder
    assert not (tmp_path / "cache" / "models").exists()  # nothing was fitted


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
    assert not (tmp_path / "cache").exists()  # refused before any demo was made


def test_cli_reward_check(tmp_path, capsys):
    argv = ["reward-check", "env_reward,graphirl", "toy/reach", "--out", str(tmp_path), "--set",
            "graphirl.iterations=20", "graphirl.embedding_size=8", "graphirl.num_frames=8"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "| graphirl |" in captured.out and "summary, figure and JSON in" in captured.out
    assert "fit graphirl (paper) on 16 scripted demos" in captured.err  # the smoke profile's 16 demos
    rec = next(r for r in iter_measurements(tmp_path / "reward-check" / "toy_reach_point_standard" / "scripted" /
                                            "smoke", "reward_check") if r.spec["labels"]["method"] == "graphirl")
    assert dict(map(tuple, rec.spec["fit"]["config"]))["iterations"] == 20  # --set wins over the profile's 2000
    assert rec.spec["params"]["heldout_demos"] == 8 and rec.spec["params"]["rollouts"] == 4
    assert main(["reward-check", "graphirll", "toy/reach", "--out", str(tmp_path)]) == 2
    assert "unknown method 'graphirll'" in capsys.readouterr().err


def test_a_detector_box_check_is_its_own_protocol_and_scores_detected_held_out_demos(tmp_path):
    result = reward_check(["graphirl"], "xarm/reach", TINY, out=tmp_path, boxes="detector",
                          overrides={"graphirl": SMALL_NETS["graphirl"]})
    assert result.folder.parts[-2] == "hand-detector"
    rec = next(iter_measurements(result.folder, "reward_check"))
    assert rec.spec["params"]["boxes"] == "detector" and rec.spec["fit"]["demos"]["boxes"] == "detector"
    assert "(detector boxes)" in (result.folder / "summary.md").read_text()
    with pytest.raises(ConfigError, match="'scripted' is a robot demonstrator"):
        reward_check(["graphirl"], "toy/reach", TINY, out=tmp_path, boxes="detector")
