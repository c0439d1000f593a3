"""Bad input, systematically: every CLI command and every file the harness reads, each kind one case.

Each CLI case runs ``irlbench.cli.main`` in-process on a copy of one finished toy workspace (a protocol run,
a demo set, a fitted GraphIRL model) and asserts a non-zero exit, a one-line error that names the input and
says the fix, no traceback, and that not one file of the workspace was added, changed or removed (so no work
was lost and none was started). The API cases check the documented exception types: the speed calibration's
reader and every task's env given bad actions.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from irlbench.cli import main
from tests.toy_task import toy_protocol

TOY = toy_protocol("toy-bad-input", ["env_reward", "graphirl"], demos=4, total_steps=120, eval_every=60, tail="""
[method_config.graphirl]
embedding_size = 8
num_frames = 8
[profiles.smoke.fit.graphirl]
iterations = 10
""")
DEMOS = ["demos", "toy/reach", "--n", "3", "--seed", "0"]
FIT = ["fit", "graphirl", "toy/reach", "--n", "4", "--set", "iterations=10", "embedding_size=8", "num_frames=8"]
UNWRITABLE = Path("/sys")  # root may write anywhere chmod forbids; not into sysfs


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A workspace with finished work in it: ``toy.toml`` run to the end, a demo set, a fitted model."""
    ws = tmp_path_factory.mktemp("finished")
    (ws / "toy.toml").write_text(TOY)
    (ws / "a-file").write_text("not a folder\n")
    out = str(ws / "results")
    assert main(["run", str(ws / "toy.toml"), "--serial", "--out", out]) == 0
    assert main([*DEMOS, "--out", out]) == 0
    assert main([*FIT, "--out", str(ws / "fitted")]) == 0  # its own folder: one graphirl model in it
    return ws


@pytest.fixture
def ws(finished, tmp_path) -> Path:
    """A private copy of the finished workspace, for a case to damage."""
    return Path(shutil.copytree(finished, tmp_path / "ws"))


def digest(folder: Path) -> dict[str, str]:
    """Every file under ``folder`` and the hash of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def one(folder: Path, pattern: str) -> Path:
    found = sorted(folder.glob(pattern))
    assert found, f"nothing matches {pattern} under {folder}"
    return found[0]


def results(ws: Path) -> Path:
    return ws / "results" / "toy-bad-input" / "smoke"


def demo_set(ws: Path) -> Path:
    """The demo set ``irlbench demos`` wrote (the one with 3 episodes)."""
    for manifest in sorted((ws / "results" / "cache" / "demos").glob("*/manifest.json")):
        if len(json.loads(manifest.read_text())["episodes"]) == 3:
            return manifest.parent
    raise AssertionError("no 3-episode demo set")


def graphirl_model(ws: Path) -> Path:
    return one(ws / "fitted" / "cache" / "models", "graphirl-*")


def truncate(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def edit_toml(ws: Path, old: str, new: str, name: str = "bad.toml") -> str:
    text = TOY.replace(old, new)
    assert text != TOY
    (ws / name).write_text(text)
    return str(ws / name)


@dataclass(frozen=True)
class Case:
    """One kind of bad input: ``argv(ws)`` after ``damage(ws)``; ``says`` are fragments of the error (``{ws}``
    and ``{out}`` are filled in), the first naming the input, the last saying the fix."""

    id: str
    argv: Callable[[Path], list[str]]
    says: tuple[str, ...]
    damage: Callable[[Path], object] = field(default=lambda ws: None)
    defect: tuple[type[BaseException], str] | None = None
    """A known defect in a file another engineer owns: (the exception it raises today, what to fix)."""

    def param(self):
        if self.defect is None:
            return pytest.param(self, id=self.id)
        raises, reason = self.defect
        return pytest.param(self, id=self.id, marks=pytest.mark.xfail(strict=True, raises=raises, reason=reason))


def out(ws: Path) -> str:
    return str(ws / "results")


def run_toy(ws: Path, *extra: str, toml: str | None = None) -> list[str]:
    return ["run", toml or str(ws / "toy.toml"), "--serial", "--out", out(ws), *extra]


def out_is_a_file(command: str, flag: str, argv: Callable[[Path], list[str]]) -> Case:
    return Case(f"out-is-a-file-{command}", lambda ws: [*argv(ws), flag, str(ws / "a-file")],
                ("a-file", "not a folder", f"pass {flag} a writable folder"))


CASES = [
    # --- protocol files ---
    Case("toml-malformed", lambda ws: run_toy(ws, toml=edit_toml(ws, "version = 1", "version = [1")),
         ("bad.toml", "not valid TOML")),
    Case("toml-unknown-field", lambda ws: run_toy(ws, toml=edit_toml(ws, "version = 1", "version = 1\ncolour = 3")),
         ("colour",)),
    Case("toml-wrong-type", lambda ws: run_toy(ws, toml=edit_toml(ws, "seeds = 1", 'seeds = "one"')),
         ("seeds",)),
    Case("toml-profile-fit-non-budget",
         lambda ws: run_toy(ws, toml=edit_toml(ws, "iterations = 10", "iterations = 10\nembedding_size = 4")),
         ("embedding_size", "preset")),
    Case("toml-missing", lambda ws: run_toy(ws, toml=str(ws / "none.toml")), ("none.toml", "does not exist")),
    Case("toml-detector-noise-out-of-range", lambda ws: run_toy(ws, toml=edit_toml(
        ws, 'demonstrator = "scripted"\n', 'demonstrator = "scripted"\nboxes = "detector"\n'
        '[demos.detector]\nhand_miss = 1.5\n')), ("bad.toml", "demos.detector", "'hand_miss'", "[0.0, 0.9]")),
    Case("toml-detector-boxes-for-a-robot-demonstrator", lambda ws: run_toy(ws, toml=edit_toml(
        ws, 'demonstrator = "scripted"\n', 'demonstrator = "scripted"\nboxes = "detector"\n')),
         ("bad.toml", "demos.boxes", "toy/reach", "boxes = 'oracle'")),
    Case("toml-detector-boxes-unknown-source", lambda ws: run_toy(ws, toml=edit_toml(
        ws, 'demonstrator = "scripted"\n', 'demonstrator = "scripted"\nboxes = "yolo"\n')),
         ("bad.toml", "demos.boxes", "yolo", "oracle, detector")),
    Case("protocol-unknown", lambda ws: ["run", "quikstart", "--out", out(ws)],
         ("unknown protocol 'quikstart'", "did you mean 'quickstart'")),
    Case("profile-unknown", lambda ws: ["run", "quickstart", "--profile", "huge", "--out", out(ws)],
         ("--profile", "'huge'", "choose from")),
    Case("profile-unknown-regress", lambda ws: ["regress", "--profile", "huge", "--out", out(ws)],
         ("--profile", "'huge'", "choose from")),
    # --- the demo cache ---
    Case("demo-npz-truncated", lambda ws: [*DEMOS, "--out", out(ws)],
         ("episode_00000.npz", "corrupt or truncated", "regenerate it with `irlbench demos"),
         damage=lambda ws: truncate(one(demo_set(ws), "*.npz"))),
    Case("demo-manifest-hash-mismatch", lambda ws: [*DEMOS, "--out", out(ws)],
         ("does not match its manifest hash", "Delete", "regenerate"),
         damage=lambda ws: (demo_set(ws) / "manifest.json").write_text(
             (demo_set(ws) / "manifest.json").read_text().replace('"sha256": "', '"sha256": "0', 1))),
    Case("demo-manifest-not-json", lambda ws: [*DEMOS, "--out", out(ws)],
         ("manifest.json", "is corrupt", "regenerate"),
         damage=lambda ws: (demo_set(ws) / "manifest.json").write_text("{not json")),
    # --- a model folder ---
    Case("model-json-not-json", lambda ws: [*FIT, "--out", str(ws / "fitted")],
         ("model.json", "is corrupt", "fit again"),
         damage=lambda ws: (graphirl_model(ws) / "model.json").write_text("{not json")),
    Case("model-weights-truncated", lambda ws: [*FIT, "--out", str(ws / "fitted")], ("weights.pt", "fit again"),
         damage=lambda ws: truncate(graphirl_model(ws) / "weights.pt")),
    Case("model-of-another-method",
         lambda ws: ["reward-check", "env_reward", "toy/reach", "--model", f"env_reward={graphirl_model(ws)}",
                     "--out", out(ws)], ("'graphirl' model, not 'env_reward'", "give a folder saved by 'env_reward'")),
    Case("model-folder-missing",
         lambda ws: ["reward-check", "graphirl", "toy/reach", "--model", f"graphirl={ws / 'nowhere'}", "--out",
                     out(ws)], ("nowhere", "no such folder", "give the folder of a saved model")),
    Case("model-folder-is-a-file",
         lambda ws: ["reward-check", "graphirl", "toy/reach", "--model", f"graphirl={ws / 'a-file'}", "--out",
                     out(ws)], ("a-file", "not a folder", "give the folder of a saved model")),
    # --- records met while resuming ---
    Case("resume-corrupt-run-record", lambda ws: run_toy(ws), ("runs/", "unreadable", "delete it"),
         damage=lambda ws: truncate(one(results(ws) / "runs", "*.json"))),
    Case("resume-run-record-not-a-record", lambda ws: run_toy(ws), ("runs/", "not a run record", "delete it"),
         damage=lambda ws: one(results(ws) / "runs", "*.json").write_text('"done"')),
    Case("resume-corrupt-measurement", lambda ws: run_toy(ws), ("measurements/", "unreadable", "delete it"),
         damage=lambda ws: truncate(one(results(ws) / "measurements", "*/*.json"))),
    Case("resume-protocol-json-corrupt", lambda ws: run_toy(ws), ("protocol.json", "unreadable", "delete it"),
         damage=lambda ws: (results(ws) / "protocol.json").write_text("{")),
    Case("resume-other-protocol-version",
         lambda ws: run_toy(ws, toml=edit_toml(ws, "version = 1", "version = 2", name="toy.toml")),
         ("not of the current version 2", "another --out", "Nothing was changed")),
    Case("report-corrupt-run-record", lambda ws: ["report", str(ws / "toy.toml"), "--out", out(ws)],
         ("runs/", "unreadable", "delete it"), damage=lambda ws: truncate(one(results(ws) / "runs", "*.json"))),
    Case("report-run-record-not-an-object", lambda ws: ["report", str(ws / "toy.toml"), "--out", out(ws)],
         ("runs/", "delete it"), damage=lambda ws: one(results(ws) / "runs", "*.json").write_text('"done"')),
    Case("report-no-records", lambda ws: ["report", str(ws / "toy.toml"), "--out", str(ws / "empty")],
         ("no finished runs", "empty", "run `irlbench run toy-bad-input")),
    Case("regress-baseline-missing",
         lambda ws: ["regress", "--protocol", str(ws / "toy.toml"), "--serial", "--baseline", str(ws / "none.json"),
                     "--out", str(ws / "regress")], ("none.json", "--update-baseline")),
    Case("regress-baseline-of-another-version",
         lambda ws: (ws / "old.json").write_text('{"fingerprint": "0123", "version": 1, "cells": {}, "engines": '
                                                 '["sb3, settings sb3-defaults"]}') and [
             "regress", "--protocol", str(ws / "toy.toml"), "--serial", "--baseline", str(ws / "old.json"),
             "--out", str(ws / "regress")],
         ("old.json", "version 1 (sb3, settings sb3-defaults)", "--update-baseline")),
    Case("regress-baseline-corrupt",
         lambda ws: ["regress", "--protocol", str(ws / "toy.toml"), "--serial", "--baseline", str(ws / "a-file"),
                     "--out", str(ws / "regress")], ("a-file", "is corrupt", "--update-baseline")),
    # --- numbers at and beyond their bounds ---
    Case("n-zero", lambda ws: ["demos", "toy/reach", "--n", "0", "--out", out(ws)], ("--n", "got 0", "at least 1")),
    Case("n-negative", lambda ws: [*FIT[:3], "--n", "-3", "--out", out(ws)], ("--n", "got -3", "at least 1")),
    Case("seed-not-an-integer", lambda ws: ["demos", "toy/reach", "--seed", "abc", "--out", out(ws)],
         ("--seed", "invalid int value: 'abc'")),
    Case("seed-negative", lambda ws: ["demos", "toy/reach", "--seed", "-1", "--out", out(ws)],
         ("--seed", "got -1", "at least 0")),
    Case("image-size-zero", lambda ws: ["demos", "toy/reach", "--image-size", "0", "--out", out(ws)],
         ("--image-size", "got 0", "at least 1")),
    Case("fit-seed-negative", lambda ws: ["reward-check", "graphirl", "toy/reach", "--fit-seed", "-2", "--out",
                                          out(ws)], ("--fit-seed", "got -2", "at least 0")),
    Case("speed-rounds-zero", lambda ws: ["speed", "--rounds", "0"], ("--rounds", "got 0", "at least 1")),
    Case("speed-sac-steps-negative", lambda ws: ["speed", "--sac-steps", "-5"], ("--sac-steps", "got -5")),
    Case("experts-zero", lambda ws: ["train-experts", "xmagical/sweep-to-top", "--experts", "0", "--root",
                                     str(ws / "experts")], ("--experts", "got 0", "at least 1")),
    Case("experts-steps-zero", lambda ws: ["train-experts", "xmagical/sweep-to-top", "--steps", "0", "--root",
                                           str(ws / "experts")], ("--steps", "got 0", "at least 1")),
    # --- unknown names ---
    Case("task-unknown", lambda ws: ["demos", "toy/rech", "--out", out(ws)],
         ("unknown task 'toy/rech'", "did you mean 'toy/reach'")),
    Case("method-unknown", lambda ws: ["fit", "xirll", "toy/reach", "--out", out(ws)],
         ("unknown method 'xirll'", "known: env_reward, graphirl")),
    Case("method-unknown-reward-check", lambda ws: ["reward-check", "grafirl", "toy/reach", "--out", out(ws)],
         ("unknown method 'grafirl'", "did you mean 'graphirl'")),
    Case("method-not-in-protocol", lambda ws: run_toy(ws, "--method", "xirl"),
         ("--method 'xirl'", "env_reward, graphirl")),
    Case("seed-not-in-profile", lambda ws: run_toy(ws, "--seed", "7"), ("--seed 7", "RL seeds: 0")),
    Case("preset-unknown", lambda ws: ["fit", "graphirl", "toy/reach", "--preset", "fast", "--out", out(ws)],
         ("preset of method 'graphirl' 'fast'", "known:")),
    Case("embodiment-unknown", lambda ws: ["demos", "toy/reach:robot", "--out", out(ws)], ("'robot'", "known:")),
    Case("view-unknown", lambda ws: ["demos", "toy/reach", "--views", "side", "--out", out(ws)],
         ("'side'", "known: top")),
    Case("demonstrator-unknown", lambda ws: ["demos", "toy/reach", "--demonstrator", "human", "--out", out(ws)],
         ("demonstrator of toy/reach 'human'", "known: scripted")),
    Case("list-unknown", lambda ws: ["list", "robots"], ("'robots'", "choose from")),
    Case("agreement-suite-unknown", lambda ws: ["agreement", "mujoco"], ("'mujoco'", "choose from")),
    # --- output paths that are files, below a file, or unwritable (checked before any work) ---
    *(out_is_a_file(name, flag, argv) for name, flag, argv in [
        ("demos", "--out", lambda ws: DEMOS),
        ("fit", "--out", lambda ws: FIT),
        ("run", "--out", lambda ws: ["run", str(ws / "toy.toml"), "--serial"]),
        ("reproduce", "--out", lambda ws: ["reproduce", str(ws / "toy.toml"), "--serial"]),
        ("report", "--out", lambda ws: ["report", str(ws / "toy.toml")]),
        ("reward-check", "--out", lambda ws: ["reward-check", "graphirl", "toy/reach"]),
        ("regress", "--out", lambda ws: ["regress", "--protocol", str(ws / "toy.toml"), "--serial",
                                         "--update-baseline", "--baseline", str(ws / "baseline.json")]),
        ("train-experts", "--root", lambda ws: ["train-experts", "xmagical/sweep-to-top"]),
        ("speed", "--out", lambda ws: ["speed", "--write", "--rounds", "1"]),
    ]),
    Case("out-below-a-file-run", lambda ws: ["run", str(ws / "toy.toml"), "--serial", "--out", str(ws / "a-file/sub")],
         ("a-file/sub", "pass --out a writable folder")),
    Case("out-below-a-file-agreement", lambda ws: ["agreement", "xmagical", "--out", str(ws / "a-file/sub"),
                                                   "--venv", str(ws / "venv")], ("a-file/sub", "writable folder")),
    Case("out-unwritable-run", lambda ws: ["run", str(ws / "toy.toml"), "--serial", "--out", str(UNWRITABLE)],
         (str(UNWRITABLE), "pass --out a writable folder")),
    Case("out-uncreatable-demos", lambda ws: [*DEMOS, "--out", str(UNWRITABLE / "irlbench-results")],
         ("/sys/irlbench-results", "pass --out a writable folder")),
    Case("out-uncreatable-reward-check", lambda ws: ["reward-check", "graphirl", "toy/reach", "--out",
                                                     str(UNWRITABLE / "irlbench-results")],
         ("/sys/irlbench-results", "pass --out a writable folder")),
]


@pytest.mark.parametrize("case", [c.param() for c in CASES])
def test_cli_refuses_bad_input_and_keeps_what_was_done(case, ws, capsys):
    case.damage(ws)
    argv = case.argv(ws)
    before = digest(ws)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's refusals
        code = e.code
    err = capsys.readouterr().err
    assert code not in (0, None), f"{argv} exited 0"
    assert "Traceback" not in err, err
    for fragment in case.says:
        assert fragment.format(ws=ws, out=out(ws)) in err, f"{fragment!r} not in {err!r}"
    assert digest(ws) == before, "files of the workspace were added, changed or removed"


@pytest.mark.parametrize("argv", [["demos", "xarm/reach", "--n", "1"], ["run", "quickstart", "--serial"]],
                         ids=["demos", "run"])
def test_a_bad_output_folder_is_one_line_and_exit_2_from_the_installed_command(argv, tmp_path):
    import subprocess
    import sys

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    done = subprocess.run([sys.executable, "-m", "irlbench.cli", *argv, "--out", str(blocker / "sub")],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"cannot write results into {blocker / 'sub'}: Not a directory; pass --out a writable folder" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # no demo cache, nothing at all


# --- files and objects read through the API -------------------------------------------------------------------


def test_a_corrupt_speed_calibration_is_an_error_naming_it_and_the_fix(tmp_path):
    from irlbench.protocols.speed import read_calibration

    path = tmp_path / "speed_calibration.json"
    path.write_text('{"ratio": 0.3,')
    with pytest.raises(ValueError, match=rf"{path}: not a speed calibration .*`irlbench speed --write`"):
        read_calibration(path)
    path.write_text('{"notes_reference_speed": -1}')
    with pytest.raises(ValueError, match="must be positive.*`irlbench speed --write`"):
        read_calibration(path)
    assert read_calibration(tmp_path / "missing.json") is None  # none written: no calibration, as designed


def test_a_measurement_of_a_saved_model_refuses_another_methods_checkpoint(finished):
    from irlbench.protocols.measure import measure, reward_check_spec
    from irlbench.tasks.errors import CorruptFileError

    folder = graphirl_model(finished)
    before = digest(finished)
    spec = reward_check_spec("toy/reach:point:standard", "scripted", views=(), image_size=8, heldout_n=2,
                             rollouts_n=1, model={"folder": str(folder)}, labels={"method": "env_reward"})
    with pytest.raises(CorruptFileError, match=r"holds a 'graphirl' model, not 'env_reward'"):
        measure(spec, finished / "results" / "cache")
    assert digest(finished) == before


def test_loading_a_model_from_a_file_is_a_corrupt_file_error(tmp_path):
    from irlbench.methods.registry import load_model
    from irlbench.tasks.errors import CorruptFileError

    path = tmp_path / "model"
    path.write_text("")
    with pytest.raises(CorruptFileError, match=f"{path}.*fit"):
        load_model(path, method="graphirl")


ENV_TASKS = ["xarm/reach", "xarm/push", "xarm/peg-in-box", "mujoco/state-pusher", "xmagical/sweep-to-top"]
REFUSED = {  # action(n) -> what the error says
    "nan": (lambda n: np.full(n, np.nan), "NaN"),
    "inf": (lambda n: np.r_[np.inf, np.zeros(n - 1)], "inf"),
    "minus-inf": (lambda n: np.r_[np.zeros(n - 1), -np.inf], "inf"),
    "too-long": (lambda n: np.zeros(n + 1), "shape"),
    "scalar": (lambda n: np.float64(0.5), "shape"),
    "batch": (lambda n: np.zeros((2, n)), "shape"),
}


@pytest.fixture(scope="module")
def envs():
    """One env per task, made once (MuJoCo scenes take a moment)."""
    from irlbench.tasks import get_task

    made = {}

    def get(name):
        if name not in made:
            task = get_task(name)
            made[name] = task.make_env(task.resolve(name))
        return made[name]

    yield get
    for env in made.values():
        env.close()


def _after(env, seed: int, actions) -> np.ndarray:
    """The observation after stepping ``actions`` from ``reset(seed)``."""
    obs, _ = env.reset(seed=seed)
    for a in actions:
        obs, *_ = env.step(a)
    return obs


@pytest.mark.parametrize("kind", REFUSED)
@pytest.mark.parametrize("name", ENV_TASKS)
def test_an_env_refuses_a_bad_action_and_is_left_as_it_was(name, kind, envs):
    env = envs(name)
    n = env.action_space.shape[0]
    make, says = REFUSED[kind]
    good = np.full(n, 0.5, np.float32)
    env.reset(seed=3)
    with pytest.raises(ValueError, match=says):  # ShapeError and the tasks' invalid-action errors are ValueErrors
        env.step(make(n))
    obs, reward, *_ = env.step(good)  # the refused step changed nothing: the episode goes on as if it never came
    np.testing.assert_array_equal(obs, _after(env, 3, [good]))


@pytest.mark.parametrize("name", ENV_TASKS)
def test_an_env_clips_a_huge_action(name, envs):
    env = envs(name)
    n = env.action_space.shape[0]
    huge = _after(env, 4, [np.full(n, 1e12), np.r_[-1e30, np.full(n - 1, 1e9)]])
    large = _after(env, 4, [np.full(n, 1e3), np.r_[-1e3, np.full(n - 1, 1e3)]])
    assert np.all(np.isfinite(huge))
    np.testing.assert_array_equal(huge, large)  # both beyond every bound: clipped to the same action
