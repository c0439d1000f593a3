"""The results summary page: every report's verdicts, one row per claim, with links."""

from __future__ import annotations

import json

from irlbench.cli import main
from irlbench.reports.summary import collect, summary_markdown, write_summary


def _folder(out, protocol, verdicts, version=3, seeds=5, runs=2, expected=4):
    folder = out / protocol / "small"
    (folder / "runs").mkdir(parents=True)
    for i in range(runs):
        (folder / "runs" / f"r{i}.json").write_text("{}")
    (folder / "protocol.json").write_text(json.dumps({"version": version, "budgets": {"seeds": seeds},
                                                      "expected_runs": expected}))
    (folder / "verdicts.json").write_text(json.dumps(verdicts))
    return folder


ROW = {"task": "mujoco/state-pusher", "claim": "graphirl > xirl", "n_a": 5, "n_b": 5, "mean_a": 0.5,
       "mean_b": 0.1, "p_value": 0.004, "p_holm": 0.008, "family": 2, "verdict": "holds", "protocol": "fig15",
       "profile": "small"}


def test_each_verdict_is_a_row_with_its_protocol_facts_and_a_link(tmp_path):
    out = tmp_path / "results"
    _folder(out, "fig15", [ROW, {**ROW, "claim": "xirl > tcn", "verdict": "differs", "mean_a": 0.0}])
    trend = {"task": "xarm/reach", "claim": "xirl degrades with fewer demos", "most": 256, "fewest": 16,
             "n_a": 3, "n_b": 3, "mean_a": 0.9, "mean_b": 0.2, "p_value": 0.05, "verdict": "holds, not significant",
             "protocol": "fig14", "profile": "small"}
    _folder(out, "fig14", [trend], version=5, seeds=3, runs=4)
    rows = collect(out)
    assert [r["claim"] for r in rows] == ["xirl degrades with fewer demos", "graphirl > xirl", "xirl > tcn"]
    dest = tmp_path / "reports" / "README.md"
    text = write_summary(out, dest).read_text()
    assert ("| `small` | 3 | 5 | 2 of 4 | mujoco/state-pusher | graphirl > xirl | 0.500 vs 0.100 | 5 / 5 | 0.004 "
            "| 0.008 (of 2) | holds | [report](../results/fig15/small/report.md) |") in text
    assert "| 0.050 | - | holds, not significant |" in text  # written before the correction: no adjusted p
    assert "0.900 (256 demos) vs 0.200 (16)" in text and "| `small` | 5 | 3 | 4 of 4 |" in text
    # a protocol with a claim and no verdicts is named as not run, with the command that runs it
    assert "## xmagical-cross-env" in text and "`irlbench reproduce xmagical-cross-env --profile small`" in text
    assert "## fig13" in text


def test_an_unreadable_verdicts_file_is_a_row_saying_so(tmp_path):
    folder = _folder(tmp_path, "fig15", [ROW])
    (folder / "verdicts.json").write_text("[{not json")
    text = summary_markdown(tmp_path)
    assert "unreadable (JSONDecodeError" in text and "rerun irlbench report" in text


def test_the_command(tmp_path, capsys):
    _folder(tmp_path, "fig15", [ROW])
    assert main(["summary", "--out", str(tmp_path)]) == 0
    assert "graphirl > xirl" in capsys.readouterr().out
    assert main(["summary", "--out", str(tmp_path / "missing")]) == 2
    assert "no results folder at" in capsys.readouterr().err


def test_archived_verdicts_close_the_page_labelled_and_counted(tmp_path):
    out = tmp_path / "results"
    _folder(out, "fig15", [ROW])
    old = _folder(tmp_path / "archive-src", "fig14", [ROW, {**ROW, "verdict": "not testable (both at the floor)"},
                                                      {**ROW, "verdict": "not testable (neither beats zero)"}])
    target = tmp_path / "archive" / "fig14-v2-small"
    old.rename(target.parent.mkdir(parents=True) or target)
    (target / "README.md").write_text("# fig14, version 2, profile small (archived 2026-12-23)\n\nmore\n")
    text = summary_markdown(out, tmp_path / "reports" / "README.md")
    assert "## Archived results (older protocol versions" in text
    assert ("- [fig14, version 2, profile small (archived 2026-12-23)](../archive/fig14-v2-small/report.md): "
            "holds: 1, not testable: 2") in text
    assert text.index("## fig15") < text.index("## Archived")
    assert "## Archived" not in summary_markdown(tmp_path / "elsewhere" / "results")  # no archive beside it
