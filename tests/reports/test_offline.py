"""The offline reward check is data: measured once, kept when the model cache is cleared, refused when corrupt."""

from __future__ import annotations

import json
import shutil

import irlbench.reports.offline as offline
import pytest
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, iter_results, run_protocol
from irlbench.reports.report import make_report
from irlbench.tasks.errors import ConfigError

from tests.protocols.test_protocol import TOY, write

TWO_COUNTS = TOY.replace('demonstrator = "scripted"', 'demonstrator = "scripted"\nfractions = [0.5, 1.0]')


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("offline")
    out = tmp / "out"
    proto = load_protocol(write(tmp, TWO_COUNTS))
    run_protocol(proto, "smoke", out, SerialExecutor())
    return proto, out


def _copy(ran, tmp_path):
    proto, out = ran
    shutil.copytree(out, tmp_path / "out")
    return proto, tmp_path / "out", tmp_path / "out" / "toy" / "smoke"


def _offline_lines(text: str) -> list[str]:
    section = text.split("## Offline reward check")[1].split("## Time")[0]
    return [line for line in section.splitlines() if line.startswith("| toy/")]


def test_rows_survive_a_cleared_model_cache_and_are_not_measured_again(ran, tmp_path, monkeypatch):
    proto, out, folder = _copy(ran, tmp_path)
    first = make_report(proto, "smoke", out).read_text()
    rows = _offline_lines(first)
    assert [r.split(" | ")[1:3] for r in rows] == [["graphirl", "3"], ["graphirl", "6"]]
    stored = json.loads((folder / offline.OFFLINE_FILE).read_text())["rows"]
    fit_keys = {r.reward_model["fit_key"] for r in iter_results(out, "toy", "smoke") if r.spec.get("demos")}
    assert {r["fit_key"] for r in stored} <= fit_keys and len(stored) == 2
    assert all(r["spread"] > 0.01 for r in stored)  # graphirl's embedding is measured for collapse too

    def must_not_measure(*a, **k):
        raise AssertionError("a stored row was measured again")

    monkeypatch.setattr(offline, "kendall_tau_on_demos", must_not_measure)
    shutil.rmtree(out / "cache" / "models")  # the fitted rewards are gone
    again = make_report(proto, "smoke", out).read_text()
    assert _offline_lines(again) == rows  # same τ, same measurement time
    assert "![reward curves, toy/reach:point:standard](reward_curves.png)" in again  # the earlier drawing
    # Measuring off shows the stored rows too.
    assert _offline_lines(make_report(proto, "smoke", out, offline_check=False).read_text()) == rows


def test_only_the_models_a_report_uses_are_loaded(ran, tmp_path, monkeypatch):
    import irlbench.reports.report as report

    proto, out, folder = _copy(ran, tmp_path)
    make_report(proto, "smoke", out)  # every row measured and stored
    loaded = []

    def counting(load):
        def wrapped(path):
            loaded.append(path.name)
            return load(path)
        return wrapped

    monkeypatch.setattr(offline, "load_model", counting(offline.load_model))
    monkeypatch.setattr(report, "load_model", counting(report.load_model))
    make_report(proto, "smoke", out)
    # Both rows are stored: only the reward fitted on the most demos is loaded, to draw its curves.
    six = next(r["fit_key"] for r in json.loads((folder / offline.OFFLINE_FILE).read_text())["rows"]
               if r["demos"] == 6)
    assert loaded == [f"graphirl-{six}"]
    loaded.clear()
    make_report(proto, "smoke", out, offline_check=False)
    assert loaded == []  # nothing measured, nothing drawn


def test_a_row_is_measured_from_the_cache_when_missing_and_a_stale_row_is_dropped(ran, tmp_path):
    proto, out, folder = _copy(ran, tmp_path)
    make_report(proto, "smoke", out)
    stored = json.loads((folder / offline.OFFLINE_FILE).read_text())["rows"]
    stale = {**stored[0], "fit_key": "0" * 16, "demos": 99}  # a fit no run of the folder uses
    offline.save_rows(folder, [stored[1], stale])  # row 0 lost, a stale row added
    text = make_report(proto, "smoke", out).read_text()
    kept = json.loads((folder / offline.OFFLINE_FILE).read_text())["rows"]
    assert sorted(r["demos"] for r in kept) == [3, 6] and "| 99 |" not in text
    remeasured = next(r for r in kept if r["demos"] == stored[0]["demos"])
    assert remeasured["tau_mean"] == pytest.approx(stored[0]["tau_mean"])  # the same model, the same τ


@pytest.mark.parametrize("content", ["{not json", json.dumps({"rows": [{"task": "toy/reach", "tau_mean": "x"}]}),
                                     json.dumps([1, 2])])
def test_a_corrupt_record_is_refused_and_the_report_is_left_alone(ran, tmp_path, content):
    proto, out, folder = _copy(ran, tmp_path)
    before = make_report(proto, "smoke", out, offline_check=False).read_text()
    (folder / offline.OFFLINE_FILE).write_text(content)
    with pytest.raises(ConfigError, match=r"offline_check\.json.*(mend or delete)"):
        make_report(proto, "smoke", out)
    assert (folder / "report.md").read_text() == before
    assert (folder / offline.OFFLINE_FILE).read_text() == content  # not overwritten either


def test_a_mistyped_optional_field_is_refused_too(ran, tmp_path):
    proto, out, folder = _copy(ran, tmp_path)
    make_report(proto, "smoke", out)
    doc = json.loads((folder / offline.OFFLINE_FILE).read_text())
    doc["rows"][1]["spread"] = "wide"
    (folder / offline.OFFLINE_FILE).write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"row 1 lacks or mistypes spread"):
        offline.load_rows(folder)
