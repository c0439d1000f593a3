"""Ray executes the same RunSpecs as the serial executor and gives the same numbers."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import RayExecutor, SerialExecutor, run_protocol
from tests.toy_task import toy_protocol

from .test_protocol import write

pytest.importorskip("ray")


def test_ray_matches_serial(tmp_path, monkeypatch):
    # Ray's workers are new processes: they find tests.toy_task through PYTHONPATH, inherited from here.
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).resolve().parents[2]))
    proto = load_protocol(write(tmp_path, toy_protocol("toy", ["env_reward"], seeds=2, total_steps=300,
                                                       eval_every=150)))
    serial = run_protocol(proto, "smoke", tmp_path / "serial", SerialExecutor())
    ex = RayExecutor(num_cpus=2, setup_hook="tests.toy_task.register")
    try:
        assert ex.parallelism == 2
        lines = []
        par = run_protocol(proto, "smoke", tmp_path / "ray", ex, progress=lambda p: lines.append(p.line()))
    finally:
        ex.close()
    assert par.finished == 2 and not par.failures, par.failures
    runs_done = [line for line in lines if line.startswith("[run ")]
    assert "[run 2/2]" in runs_done[-1] and "ETA" in runs_done[-1]
    assert lines[-1].startswith("[measure 2/2] zero_action")  # measurements run on Ray too, after the runs
    for path in sorted((serial.folder / "measurements").rglob("*.json")):
        a = json.loads(path.read_text())["values"]
        assert a == json.loads((par.folder / path.relative_to(serial.folder)).read_text())["values"]
    for path in sorted((serial.folder / "runs").glob("*.json")):
        a = json.loads(path.read_text())["curve"]
        b = json.loads((par.folder / "runs" / path.name).read_text())["curve"]
        assert a == b
