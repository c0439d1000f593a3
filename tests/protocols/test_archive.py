"""`irlbench archive`: old results move to a labelled archive folder; with --stale only the re-keyed runs do."""

from __future__ import annotations

import json

import pytest

from irlbench.cli import main
from irlbench.protocols.archive import archive_results
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.tasks.errors import ConfigError

from .test_protocol import TOY, write


def _runs(folder):
    return {p.name: p.read_bytes() for p in (folder / "runs").glob("*.json")}


def test_a_whole_folder_is_archived_with_a_readme_and_the_protocol_runs_afresh(tmp_path):
    out, archive = tmp_path / "results", tmp_path / "archive"
    proto = load_protocol(write(tmp_path, TOY))
    run_protocol(proto, "smoke", out, SerialExecutor(), measure=())
    before = _runs(out / "toy" / "smoke")
    assert len(before) == 4
    rc = main(["archive", str(tmp_path / "toy.toml"), "--profile", "smoke", "--out", str(out),
               "--archive", str(archive), "--why", "made before the engine change"])
    assert rc == 0
    target = archive / "toy-v1-smoke"
    assert not (out / "toy" / "smoke").exists() and _runs(target) == before  # moved, byte for byte
    readme = (target / "README.md").read_text()
    assert "4 run record(s)" in readme and "made before the engine change" in readme
    assert "toy/reach:point:standard, graphirl: 2" in readme and "settings" in readme
    with pytest.raises(ConfigError, match="no results of toy at profile smoke"):
        archive_results(proto, "smoke", out, archive, "again")
    # The same folder again (a rerun made the same version's results): refused, nothing moved
    run_protocol(proto, "smoke", out, SerialExecutor(), measure=())
    with pytest.raises(ConfigError, match="exists: archive into another folder"):
        archive_results(proto, "smoke", out, archive, "again")
    assert len(_runs(out / "toy" / "smoke")) == 4
    with pytest.raises(ConfigError, match="say why"):
        archive_results(proto, "smoke", out, tmp_path / "elsewhere", "  ")


def test_stale_moves_only_the_runs_the_current_grid_no_longer_holds(tmp_path):
    out, archive = tmp_path / "results", tmp_path / "archive"
    run_protocol(load_protocol(write(tmp_path, TOY)), "smoke", out, SerialExecutor(), measure=())
    folder = out / "toy" / "smoke"
    before = _runs(folder)
    # A change that re-keys GraphIRL's fits (and so its runs) and leaves the env reward's runs as they were
    changed = load_protocol(write(tmp_path, TOY.replace("iterations = 30", "iterations = 40")))
    with pytest.raises(ConfigError, match="none is stale"):
        archive_results(load_protocol(write(tmp_path, TOY)), "smoke", out, archive, "nothing changed",
                        stale_only=True)
    done = archive_results(changed, "smoke", out, archive, "GraphIRL's budget changed", stale_only=True)
    assert done.runs == 2 and done.kept == 2
    moved, kept = _runs(done.folder), _runs(folder)
    assert {json.loads(b)["spec"]["method"] for b in moved.values()} == {"graphirl"}
    assert {json.loads(b)["spec"]["method"] for b in kept.values()} == {"env_reward"}
    assert {**moved, **kept} == before
    assert "the other 2 run(s) stayed" in (done.folder / "README.md").read_text()
    summary = run_protocol(changed, "smoke", out, SerialExecutor(), measure=())
    assert summary.skipped == 2 and summary.finished == 2  # the env reward's runs resume, GraphIRL's rerun
