"""FitSpec keys and fit_or_load: one model per key, a method's code version in the key, the CLI's fit in the cache."""

from __future__ import annotations

import json

import pytest

from irlbench.methods.base import RewardLearner
from irlbench.methods.fitting import FitSpec, fit_or_load, is_fitted, model_folder
from irlbench.methods.graphirl import GraphIRLLearner
from irlbench.methods.registry import registered
from irlbench.protocols.spec import RLConfig, RunSpec
from irlbench.tasks.demos import DemoSelection
from tests.methods.conftest import TEST_GRAPHIRL

DEMOS = DemoSelection(specs=("toy/reach",), demonstrator="scripted", n=4, seed=0)
CONFIG = tuple(sorted({**TEST_GRAPHIRL, "iterations": 60, "log_every": 20}.items()))


def test_key_is_stable_and_hashes_what_fixes_the_model():
    fit = FitSpec("graphirl", CONFIG, DEMOS, fit_seed=0)
    assert fit.key == FitSpec("graphirl", CONFIG, DEMOS, fit_seed=0, preset="anything").key  # a label only
    others = [FitSpec("graphirl", CONFIG, DEMOS, fit_seed=1),
              FitSpec("graphirl", CONFIG[1:], DEMOS),
              FitSpec("graphirl", CONFIG, DemoSelection(**{**DEMOS.__dict__, "n": 5})),
              FitSpec("graphirl", CONFIG, DEMOS, code_version=2)]
    assert len({fit.key, *(o.key for o in others)}) == 5
    assert FitSpec.from_json(json.loads(json.dumps(fit.to_json()))) == fit


def test_run_spec_fit_carries_the_method_code_version():
    rl = RLConfig(total_steps=10, eval_every=10, eval_episodes=1)
    v1 = RunSpec("p", "toy/reach", "graphirl", 0, rl, DEMOS, CONFIG)
    v2 = RunSpec("p", "toy/reach", "graphirl", 0, rl, DEMOS, CONFIG, method_code=2)
    assert v1.fit.code_version == 1 and v2.fit.code_version == 2
    assert v1.fit.key != v2.fit.key and v1.run_id != v2.run_id  # an edited method reuses no stale model or run
    assert "method_code" not in v1.content() and v2.content()["method_code"] == 2


def test_fit_or_load_fits_once_per_key(tmp_path, monkeypatch):
    fit = FitSpec("graphirl", CONFIG, DEMOS, preset="paper")
    assert not is_fitted(fit, tmp_path)
    model = fit_or_load(fit, tmp_path, speed=lambda: 123.0)
    folder = model_folder(fit, tmp_path)
    assert is_fitted(fit, tmp_path) and folder.name == f"graphirl-{fit.key}"
    assert model.meta["fit_speed_ref"] == 123.0 and model.meta["preset"] == "paper"
    record = json.loads((folder / "fit.json").read_text())
    assert record["fit"]["key"] == fit.key and record["curve"]  # the loss curve is kept beside the model

    def no_fit(*args, **kwargs):
        raise AssertionError("a cached model was fitted again")

    monkeypatch.setattr(GraphIRLLearner, "_fit", no_fit)
    again = fit_or_load(fit, tmp_path)
    assert type(again) is type(model) and again.meta["fit_seconds"] == model.meta["fit_seconds"]


def test_a_new_code_version_of_a_method_fits_a_new_model(tmp_path):
    class GraphIRLv2(GraphIRLLearner):
        code_version = 2

    with registered("graphirl", GraphIRLv2):
        old = FitSpec("graphirl", CONFIG, DEMOS)
        new = FitSpec("graphirl", CONFIG, DEMOS, code_version=GraphIRLv2.code_version)
        fit_or_load(old, tmp_path)
        assert not is_fitted(new, tmp_path)
        fit_or_load(new, tmp_path)
        assert is_fitted(new, tmp_path) and model_folder(new, tmp_path) != model_folder(old, tmp_path)


def test_presets_are_named_and_unknown_ones_list_the_known():
    assert RewardLearner.presets["paper"].values == {}
    with pytest.raises(KeyError, match=r"unknown preset of method 'xirl' 'gpu'; known: cpu, paper"):
        from irlbench.methods.xirl import XIRLLearner

        XIRLLearner.preset("gpu")


def test_cli_fit_writes_into_the_results_cache_and_loads_it_again(tmp_path, capsys):
    from irlbench.cli import main

    argv = ["fit", "graphirl", "toy/reach", "--n", "4", "--demonstrator", "scripted", "--out", str(tmp_path),
            "--set", *(f"{k}={json.dumps(v)}" for k, v in CONFIG)]
    assert main(argv) == 0
    out = capsys.readouterr()
    assert "fitting fit graphirl (paper) on 4 scripted demos" in out.err and "Kendall tau" in out.out
    models = list((tmp_path / "cache" / "models").iterdir())
    assert len(models) == 1 and (models[0] / "model.json").exists()
    assert main(argv) == 0
    assert "loading" in capsys.readouterr().err and len(list((tmp_path / "cache" / "models").iterdir())) == 1
