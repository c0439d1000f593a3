"""The GPU machine's check script, run here with the CPU as its device (this machine has no GPU)."""

from __future__ import annotations

import json

import pytest

from irlbench.tools import device_check


def test_without_cuda_the_check_says_so_and_exits_2(capsys):
    torch = pytest.importorskip("torch")
    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the slow test runs the real check")
    assert device_check.main([]) == 2
    assert "torch sees no CUDA device here" in capsys.readouterr().err


@pytest.mark.slow
def test_the_check_runs_every_step_and_prints_its_verdict(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("RAY_TMPDIR", "/tmp")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    rc = device_check.main(["--device", "cpu", "--json", str(tmp_path / "check.json")])
    out = capsys.readouterr().out
    assert rc == 0, out
    for name in ("environment", "fit on the device", "fit through Ray", "run through Ray"):
        assert f"PASS {name} (" in out
    assert "asked for 1 GPU, trained on cpu" in out and "asked for 0.25 GPU, got GPU(s) ['0']" in out
    assert out.strip().splitlines()[-1] == "device check: PASS"
    doc = json.loads((tmp_path / "check.json").read_text())
    assert [c["ok"] for c in doc["checks"]] == [True] * 4
