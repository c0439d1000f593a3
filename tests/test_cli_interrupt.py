"""Stopping `irlbench run` (SIGTERM, Ctrl-C) and failed runs: a clean message with the exact command to resume."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

import irlbench.cli
from irlbench.cli import main
from tests.protocols.test_protocol import write
from tests.sigterm import DUMPS, sigterm_after_fit
from tests.toy_task import toy_protocol

ROOT = Path(__file__).resolve().parents[1]
# A driver that knows the toy task, as `irlbench` would with an outside task installed.
DRIVER = ("import sys; from tests.toy_task import register; register(); from irlbench.cli import main; "
          "sys.exit(main(sys.argv[1:]))")


def test_sigterm_during_a_run_stops_cleanly_with_the_command_to_resume(tmp_path):
    # 20000 SAC steps take minutes: the run is still training when the signal comes.
    proto = write(tmp_path, toy_protocol("toy", ["env_reward"], total_steps=20000, eval_every=10000))
    out = tmp_path / "my results"
    path = os.pathsep.join(p for p in (os.environ.get("PYTHONPATH"), str(ROOT)) if p)
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1", "PYTHONPATH": path}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, "run", str(proto), "--serial", "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stdout, stderr, stopped_s = sigterm_after_fit(proc, watchdog_s=120)
    assert proc.returncode == 143, (proc.returncode, stderr)
    assert stopped_s < 30
    assert "irlbench: terminated (SIGTERM); finished runs are kept" in stderr
    assert f"rerun: irlbench run {proto} --profile smoke --out '{out}' --serial" in stderr
    for dump in DUMPS:
        assert dump not in stderr, stderr
    assert not list((out / "toy" / "smoke" / "runs").glob("*.json"))  # the interrupted run left no record


def test_an_interrupted_run_prints_the_exact_command_to_resume(tmp_path, capsys, monkeypatch):
    import irlbench.protocols.runner as runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_protocol", interrupted)
    proto = write(tmp_path, toy_protocol("toy", ["env_reward"]))
    out = tmp_path / "out"
    rc = main(["run", str(proto), "--serial", "--out", str(out), "--task", "toy/reach", "--no-reuse"])
    assert rc == 130
    err = capsys.readouterr().err
    assert (f"irlbench: interrupted; finished runs are kept, to resume, rerun: irlbench run {proto} --profile smoke "
            f"--out {out} --task toy/reach --no-reuse --serial") in err
    # Elsewhere the handler is put back: main leaves the caller's SIGTERM handling as it found it.
    assert signal.getsignal(signal.SIGTERM) is not irlbench.cli._on_sigterm


@pytest.mark.parametrize("command", ["run", "reproduce"])
def test_failed_runs_end_with_the_command_that_retries_them(tmp_path, capsys, monkeypatch, command):
    import irlbench.protocols.runner as runner

    worker = runner._worker

    def failing_runs(kind, item, cache):
        if kind == "run" and item.seed == 0:
            raise RuntimeError("the run broke")
        return worker(kind, item, cache)

    monkeypatch.setattr(runner, "_worker", failing_runs)
    monkeypatch.setattr(irlbench.cli, "DEFAULT_OUT", tmp_path / "results")  # the default --out: not repeated
    proto = write(tmp_path, toy_protocol("toy", ["env_reward"], seeds=2))
    assert main([command, str(proto), "--serial"]) == 1
    captured = capsys.readouterr()
    err = captured.err
    assert "1 runs finished" in captured.out  # the other seed's run is kept
    assert "FAILED run: env_reward on toy/reach:point:standard seed 0 (sbx):\n  RuntimeError: the run broke\n" in err
    assert f"1 failed; finished runs are kept. To retry the failed ones, rerun: irlbench {command} {proto} " \
           "--profile smoke --serial\n" in err
