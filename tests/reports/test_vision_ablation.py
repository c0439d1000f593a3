"""The vision presets' ablation tool: a cell is fitted, measured on the robot, recorded, resumed and tabled."""

from __future__ import annotations

import json
import math

from irlbench.tools import vision_ablation as va

TINY = {**va.BASE, "image_size": 16, "iterations": 2, "num_frames": 4, "batch_size": 2}
BUDGETS = {"heldout_demos": 2, "rollouts": 2, "goal_pairs": 2}


def test_a_cell_is_fitted_measured_on_the_robot_and_tabled(tmp_path, monkeypatch):
    cell = va.CELLS[1]  # lr 1e-4
    doc = va.measure_cell(tmp_path, "xirl", "xarm/reach", cell, base=TINY, demos=3, budgets=BUDGETS)
    assert doc["config"]["learning_rate"] == 1e-4 and doc["config"]["encoder"] == "small_cnn"
    assert doc["fit_seconds"] > 0 and doc["fit_speed_ref"] > 0
    v = doc["values"]
    assert v["goal_pairs"] == 2 and 0 <= v["goal_specificity"] <= 1 and "tau_robot" in v and "spread_centred" in v
    path = va.record_path(tmp_path, "xirl", "xarm/reach", cell)
    assert json.loads(path.read_text())["fit_key"] == doc["fit_key"]
    report = va.write_report(tmp_path, tmp_path / "table").read_text()
    assert "| xarm/reach | xirl | lr 1e-4 |" in report
    assert f"1 of {len(va.TASKS) * len(va.METHODS) * len(va.CELLS)} cells measured" in report
    assert "- xarm/peg-in-box / lifs / ResNet-18, lr 1e-4, wd 1e-4" in report  # the cells left are listed
    # a second cell shares nothing it should not: another config is another fit
    other = va.run_spec("xirl", "xarm/reach", va.CELLS[0], TINY, 3)
    assert other.fit.key != doc["fit_key"]


def _cell(method, task, cell, seconds=100.0, tau=0.3, sep=0.6, spread=0.8):
    config = {**va.BASE, **dict(cell.changes)}
    return {"method": method, "task": task, "cell": cell.name, "changes": dict(cell.changes), "config": config,
            "fit_seconds": seconds, "fit_speed_ref": 573.0,
            "values": {"tau_robot": tau, "separation_robot": sep, "spread_centred": spread}}


def _cells(method="xirl", **per_cell):
    """Every preset cell on both tasks with the defaults of ``_cell``, overridden per cell slug."""
    out = []
    for c in va.CELLS:
        if set(dict(c.changes)) <= set(va.PRESET_FIELDS):
            for t in va.TASKS:
                out.append(_cell(method, t, c, **per_cell.get(c.slug, {})))
    return out


def test_the_closest_preset_to_the_reference_that_passes_every_condition_is_chosen():
    assert va.distance_to_reference({"encoder": "resnet18", "learning_rate": 1e-5, "weight_decay": 1e-4}) == (0, 0)
    assert va.distance_to_reference(dict(va.BASE)) == (3, math.log10(30))
    # all equal and cheap: the reference's optimizer on the small CNN wins (only the encoder differs), then the
    # ResNet-18 corner (only the learning rate differs, by a decade)
    ch = va.choose_preset(_cells(), "xirl")
    assert ch.cell == "lr 1e-5, wd 1e-4 (the reference's optimizer)" and ch.rejected == () and ch.unmeasured == ()
    assert ch.config == {"encoder": "small_cnn", "learning_rate": 1e-5, "weight_decay": 1e-4}
    ch = va.choose_preset(_cells(**{"learningrate=1e-05-weightdecay=0.0001": {"spread": 0.0}}), "xirl")
    assert ch.cell == "ResNet-18, lr 1e-4, wd 1e-4"
    assert ch.config == {"encoder": "resnet18", "learning_rate": 1e-4, "weight_decay": 1e-4}


def test_a_preset_is_rejected_for_time_collapse_or_a_worse_robot_measure_and_says_why():
    slow = {"seconds": 2000.0}
    cells = _cells(**{"encoder=resnet18-learningrate=0.0001-weightdecay=0.0001": slow,
                      "encoder=resnet18": slow,
                      "learningrate=1e-05-weightdecay=0.0001": {"tau": -0.2},  # learns nothing
                      "learningrate=1e-05": {"tau": -0.2},                    # learns nothing
                      "learningrate=0.0001-weightdecay=0.0001": {"spread": 0.04},  # collapses
                      "weightdecay=0.0001": {"sep": 0.3},                     # separates worse
                      })
    ch = va.choose_preset(cells, "xirl")
    assert ch.cell == "lr 1e-4"  # the closest left: 3 fields off, one decade of learning rate
    why = dict(ch.rejected)
    assert list(why) == ["lr 1e-5, wd 1e-4 (the reference's optimizer)", "ResNet-18, lr 1e-4, wd 1e-4",
                         "lr 1e-5 (the reference's)",
                         "lr 1e-4, wd 1e-4 (the reference's weight decay)", "weight decay 1e-4 (the reference's)",
                         "ResNet-18 (the reference's encoder, random init)"]  # in order of distance to the reference
    assert why["ResNet-18, lr 1e-4, wd 1e-4"].startswith("fit 2000 s > 300 s")
    assert "τ robot -0.20 vs the cpu preset's 0.30" in why["lr 1e-5 (the reference's)"]
    assert "embedding collapses (centred spread 0.04)" in why["lr 1e-4, wd 1e-4 (the reference's weight decay)"]
    assert "separation 0.30 vs the cpu preset's 0.60" in why["weight decay 1e-4 (the reference's)"]


def test_a_cells_cost_is_the_fastest_cell_doing_the_same_arithmetic():
    # the cpu preset's cell was slowed by other work: its lr 1e-4 sibling (same arithmetic) says what it costs
    cells = [c for c in _cells(**{"base": {"seconds": 900.0}, "learningrate=0.0001": {"seconds": 120.0}})
             if c["changes"] in ({}, {"learning_rate": 1e-4}, {"encoder": "resnet18"})]
    base = next(c for c in cells if c["cell"] == va.CELLS[0].name)
    assert va.cost(cells, base) == 120.0
    resnet = next(c for c in cells if c["changes"] == {"encoder": "resnet18"})
    assert va.cost(cells, resnet) == 100.0  # another encoder: its own cells only


def test_cells_measured_on_one_task_only_are_not_candidates():
    cells = [c for c in _cells() if not (c["changes"] and c["task"] == "xarm/peg-in-box")]
    ch = va.choose_preset(cells, "xirl")
    assert ch.cell == va.CELLS[0].name and len(ch.unmeasured) == 7
    assert va.choose_preset([], "tcn").cell is None


def test_a_cost_only_cell_is_timed_without_a_fit_and_a_full_measurement_replaces_it(tmp_path):
    resnet = next(c for c in va.CELLS if c.changes == (("encoder", "resnet18"),))
    doc = va.estimate_cell(tmp_path, "xirl", "xarm/reach", resnet, base=TINY, demos=3)
    assert doc["estimated"] and doc["values"] == {} and doc["fit_iter_s"] > 0 and doc["fit_speed_ref"] > 0
    assert doc["fit_seconds"] == doc["fit_iter_s"] * TINY["iterations"]
    assert va.cost_path(tmp_path, "xirl", "xarm/reach", resnet).exists()
    assert not va.record_path(tmp_path, "xirl", "xarm/reach", resnet).exists()  # a resumed run still fits it
    report = va.write_report(tmp_path, tmp_path / "table").read_text()
    assert "0 of" in report and "1 more timed only" in report and "ResNet-18 (the reference's encoder, random " \
        "init) (cost only) | ≈ " in report
    full = {**doc, "estimated": False, "values": {"tau_robot": 0.1}}
    va.write_json(va.record_path(tmp_path, "xirl", "xarm/reach", resnet), full)
    cells = va.read_cells(tmp_path)
    assert len(cells) == 1 and not cells[0]["estimated"]


def test_an_estimated_cost_rules_a_cell_out_but_never_in():
    cells = _cells(**{"learningrate=1e-05-weightdecay=0.0001": {"spread": 0.0}})  # the closest small CNN collapses
    for c in cells:
        if c["changes"].get("encoder") == "resnet18":
            c["estimated"], c["values"] = True, {}
    slow = [{**c, "fit_seconds": 5000.0} if c.get("estimated") else c for c in cells]
    ch = va.choose_preset(slow, "xirl")
    assert ch.cell == "lr 1e-5 (the reference's)"
    assert dict(ch.rejected)["ResNet-18, lr 1e-4, wd 1e-4"].startswith("fit ≈ 5000 s > 300 s (estimated")
    cheap = va.choose_preset(cells, "xirl")  # estimated within the bound: not a candidate until it is fitted
    assert cheap.cell == "lr 1e-5 (the reference's)" and "ResNet-18, lr 1e-4, wd 1e-4" in cheap.unmeasured


def test_each_vision_methods_cpu_preset_is_the_committed_ablations_choice():
    """The presets are chosen from the measured table: a new measurement that changes a choice fails here until the
    method's ``cpu`` preset follows it (or the rule is changed, with its reason)."""
    from pathlib import Path

    from irlbench.methods.registry import get_learner

    table = Path(__file__).resolve().parents[2] / "reports" / "ablations" / "vision-presets.json"
    cells = json.loads(table.read_text())["cells"]
    for method in va.METHODS:
        choice = va.choose_preset(cells, method)
        assert choice.cell is not None, f"{method}: no cell of the committed ablation qualifies"
        assert dict(get_learner(method).preset("cpu").values) == choice.config, (method, choice.cell)
