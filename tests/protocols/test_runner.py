"""The runner: stages, caching, atomic results, and resuming an interrupted protocol."""

from __future__ import annotations

import json
import shutil

import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import ProtocolMismatchError, SerialExecutor, run_protocol
from irlbench.protocols.spec import RunResult

from .test_protocol import TOY, write


class Interrupt(BaseException):
    """Stands in for Ctrl-C: not an Exception, so no executor swallows it."""


def test_interrupted_protocol_resumes_without_loss_or_duplicates(tmp_path):
    proto = load_protocol(write(tmp_path, TOY))
    out = tmp_path / "out"
    seen: list[str] = []

    def stop_after_first_run(p):
        seen.append(f"{p.stage}:{p.label}")
        if p.stage == "run" and p.done == 1:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_protocol(proto, "smoke", out, SerialExecutor(), progress=stop_after_first_run)
    runs_dir = out / "toy" / "smoke" / "runs"
    first = sorted(runs_dir.glob("*.json"))
    assert len(first) == 1
    kept = first[0].read_bytes()
    assert [s.split(":")[0] for s in seen] == ["demos", "fit", "fit", "run"]

    resumed: list[str] = []
    summary = run_protocol(proto, "smoke", out, SerialExecutor(), progress=lambda p: resumed.append(p.stage))
    assert summary.skipped == 1 and summary.finished == 3 and not summary.failures
    # Demos and models came from the cache; then the measurements: zero action per seed, the offline check and
    # the reward curves of graphirl's fit.
    assert resumed == ["run", "run", "run", "measure", "measure", "measure", "measure"]
    assert summary.measured == 4
    files = sorted(runs_dir.glob("*.json"))
    assert len(files) == 4 and first[0].read_bytes() == kept
    assert {f.stem for f in files} == {r.run_id for r in proto.expand("smoke")}
    assert not list(out.rglob("*.tmp*"))
    res = RunResult.load(files[0])
    assert res.curve[0]["step"] == 0 and res.curve[-1]["step"] == 300
    assert {"success", "score", "env_return", "learned_return"} <= set(res.final)

    again = run_protocol(proto, "smoke", out, SerialExecutor())
    assert again.skipped == 4 and again.finished == 0 and again.measured == 0


def test_measurements_resume_and_a_deleted_record_is_measured_again_with_identical_values(tmp_path):
    from irlbench.protocols.records import MeasureRecord

    proto = load_protocol(write(tmp_path, TOY))
    out = tmp_path / "out"
    first = run_protocol(proto, "smoke", out, SerialExecutor())
    folder = out / "toy" / "smoke" / "measurements"
    kinds = sorted(p.parent.name for p in folder.glob("*/*.json"))
    assert kinds == ["episodes", "offline", "zero_action", "zero_action"] and first.measured == 4
    assert {m.id for m in first.measurements} == {p.stem for p in folder.glob("*/*.json")}
    before = {p.name: MeasureRecord.load(p) for p in folder.glob("*/*.json")}
    stages: list[str] = []
    assert run_protocol(proto, "smoke", out, SerialExecutor(), progress=lambda p: stages.append(p.stage)).measured == 0
    assert stages == []  # nothing to do: no stage, no executor work
    for kind in ("offline", "zero_action", "episodes"):
        path = next((folder / kind).glob("*.json"))
        path.unlink()
        again = run_protocol(proto, "smoke", out, SerialExecutor())
        assert again.measured == 1 and not again.failures
        rec = MeasureRecord.load(path)
        assert rec.values == before[path.name].values and rec.spec == before[path.name].spec, kind


def test_a_finished_protocol_starts_no_executor(tmp_path):
    proto = load_protocol(write(tmp_path, TOY.replace("seeds = 2", "seeds = 1")))
    out = tmp_path / "out"
    run_protocol(proto, "smoke", out, SerialExecutor())
    started: list[int] = []
    summary = run_protocol(proto, "smoke", out, lambda: started.append(1) or SerialExecutor())
    assert started == [] and summary.skipped == 2


def test_same_run_spec_gives_same_numbers(tmp_path):
    proto = load_protocol(write(tmp_path, TOY.replace("seeds = 2", "seeds = 1")))
    a = run_protocol(proto, "smoke", tmp_path / "a", SerialExecutor())
    b = run_protocol(proto, "smoke", tmp_path / "b", SerialExecutor())
    for path in sorted((a.folder / "runs").glob("*.json")):
        ca = json.loads(path.read_text())["curve"]
        cb = json.loads((b.folder / "runs" / path.name).read_text())["curve"]
        assert ca == cb


def test_results_of_another_protocol_version_are_not_mixed(tmp_path):
    out = tmp_path / "out"
    run_protocol(load_protocol(write(tmp_path, TOY.replace("seeds = 2", "seeds = 1"))), "smoke", out,
                 SerialExecutor())
    before = sorted(p.read_bytes() for p in (out / "toy" / "smoke" / "runs").glob("*.json"))
    one_seed = TOY.replace("seeds = 2", "seeds = 1")
    changed = load_protocol(write(tmp_path, one_seed.replace("version = 1", "version = 2")))
    with pytest.raises(ProtocolMismatchError, match=r"holds 2 runs of protocol 'toy' version 1.*--allow-mixed"):
        run_protocol(changed, "smoke", out, SerialExecutor())
    assert sorted(p.read_bytes() for p in (out / "toy" / "smoke" / "runs").glob("*.json")) == before


def test_a_failing_fit_is_reported_and_other_runs_finish(tmp_path, monkeypatch):
    proto = load_protocol(write(tmp_path, TOY.replace("seeds = 2", "seeds = 1")))
    import irlbench.methods.graphirl as g

    def broken(self, *a, **k):
        raise RuntimeError("boom")

    monkeypatch.setattr(g.GraphIRLLearner, "_fit", broken)
    summary = run_protocol(proto, "smoke", tmp_path / "out", SerialExecutor())
    assert summary.finished == 1  # env_reward
    assert any("boom" in err for _, err in summary.failures)
    assert any("skipped" in err for _, err in summary.failures)


def test_select_runs_by_task_and_method(tmp_path):
    from irlbench.protocols.runner import select_runs
    from irlbench.tasks.errors import ConfigError

    text = TOY.replace('tasks = ["toy/reach"]', 'tasks = ["toy/reach:point", "toy/reach:slow"]')
    proto = load_protocol(write(tmp_path, text))
    runs = proto.expand("smoke")
    picked = select_runs(runs, tasks=["toy/reach:slow"], methods=["graphirl"])
    assert {(r.task, r.method) for r in picked} == {("toy/reach:slow:standard", "graphirl")} and len(picked) == 2
    with pytest.raises(ConfigError, match="matches none of the protocol's tasks"):
        select_runs(runs, tasks=["toy/other"])
    summary = run_protocol(proto, "smoke", tmp_path / "out", SerialExecutor(), methods=["env_reward"],
                           tasks=["toy/reach:point"])
    assert summary.total == 2 and summary.finished == 2


def test_a_protocol_runs_seed_by_seed_and_the_seeds_add_up_to_the_whole(tmp_path):
    """``irlbench run --seed N``: only that RL seed's runs (and the fits they read); the next seed adds its own and
    skips none of the first; an unknown seed is refused naming the profile's seeds."""
    from irlbench.cli import main
    from irlbench.protocols.runner import select_runs
    from irlbench.tasks.errors import ConfigError

    proto = load_protocol(write(tmp_path, TOY))
    runs = proto.expand("smoke")
    assert {r.seed for r in runs} == {0, 1}
    assert {r.seed for r in select_runs(runs, seeds=[1])} == {1}
    with pytest.raises(ConfigError, match="--seed 5 is not one of the profile's RL seeds: 0, 1"):
        select_runs(runs, seeds=[5])
    toml, out = str(write(tmp_path, TOY)), str(tmp_path / "out")
    assert main(["run", toml, "--profile", "smoke", "--serial", "--out", out, "--seed", "1"]) == 0
    folder = tmp_path / "out" / proto.name / "smoke" / "runs"
    first = {p.name: p.read_bytes() for p in folder.glob("*.json")}
    assert {json.loads(b)["spec"]["seed"] for b in first.values()} == {1} and len(first) == len(runs) // 2
    summary = run_protocol(proto, "smoke", tmp_path / "out", SerialExecutor())
    assert summary.skipped == len(first) and summary.finished == len(runs) - len(first)
    assert all((folder / name).read_bytes() == b for name, b in first.items())  # seed 1's runs untouched


def test_a_run_another_protocol_computed_is_reused_not_retrained(tmp_path):
    out = tmp_path / "out"
    first = run_protocol(load_protocol(write(tmp_path, TOY)), "smoke", out, SerialExecutor())
    assert first.finished == 4 and first.reused == 0
    sources = {r.spec["seed"]: r for r in map(RunResult.load, (out / "toy" / "smoke" / "runs").glob("*.json"))
               if r.spec["method"] == "env_reward"}
    # Another protocol whose env_reward runs are the same computation (another name; per-seed fit seeds, which
    # env_reward, fitting nothing, does not depend on), plus a third seed nobody has computed yet.
    other = (TOY.replace('name = "toy"', 'name = "toy-env"\nreward_seeds = "per_seed"')
             .replace('["env_reward", "graphirl"]', '["env_reward"]').replace("seeds = 2", "seeds = 3")
             .split("[method_config.graphirl]")[0])  # graphirl's tables go with graphirl
    proto = load_protocol(write(tmp_path, other))
    stages: list[str] = []
    summary = run_protocol(proto, "smoke", out, SerialExecutor(), progress=lambda p: stages.append(p.stage))
    assert summary.reused == 2 and summary.finished == 1  # seed 2 only; then each seed's zero-action reference
    assert stages == ["fit", "run", "measure", "measure", "measure"]
    copies = {r.spec["seed"]: r for r in map(RunResult.load, (out / "toy-env" / "smoke" / "runs").glob("*.json"))}
    assert {r.run_id for r in copies.values()} == {r.run_id for r in proto.expand("smoke")}
    for seed in (0, 1):
        assert copies[seed].curve == sources[seed].curve and copies[seed].spec["protocol"] == "toy-env"
        assert copies[seed].reused_from == {"protocol": "toy", "profile": "smoke", "run_id": sources[seed].run_id}
    assert not copies[2].reused_from
    # Opting out trains them here; a different RL budget is a different computation and is never reused.
    shutil.rmtree(out / "toy-env")
    assert run_protocol(proto, "smoke", out, SerialExecutor(), reuse=False).reused == 0
    shutil.rmtree(out / "toy-env")
    longer = load_protocol(write(tmp_path, other.replace("total_steps = 300", "total_steps = 450")))
    assert run_protocol(longer, "smoke", out, SerialExecutor()).reused == 0
