"""Live progress of the RL stage: the board's arithmetic, updates from the serial and Ray executors, the
terminal and log renderers, and progress that fails without failing a run."""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import pytest

from irlbench.protocols.progress import ActiveRun, ProgressPrinter, RunBoard, status_line
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import Executor, Progress, SerialExecutor, run_protocol
from tests.toy_task import toy_protocol

from .test_protocol import write

ROOT = Path(__file__).resolve().parents[2]
SB3 = 'backend = "sb3"\n'  # into [profiles.smoke.rl]: torch's SAC, no JAX compile (a toy run takes seconds)


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def toy(tmp_path, seeds: int = 1, total_steps: int = 300):
    return load_protocol(write(tmp_path, toy_protocol("toy", ["env_reward"], seeds=seeds, total_steps=total_steps,
                                                      eval_every=total_steps // 2, tail=SB3)))


# --- the board ---------------------------------------------------------------------------------------------


def test_the_board_measures_the_rate_from_reported_steps_and_the_eta_from_the_steps_left():
    clock = Clock()
    board = RunBoard([("a", 1000), ("b", 1000), ("c", 2000)], clock=clock)
    assert board.rate() is None and board.eta_s() is None and board.active() == []
    clock.now += 5
    board.update(0, 0, 1000)
    board.update(1, 0, 1000)  # started, nothing done yet: still no rate, so no ETA
    assert board.rate() is None and board.eta_s() is None
    assert board.active() == [ActiveRun("a", 0, 1000), ActiveRun("b", 0, 1000)]
    clock.now += 5  # 10 s into the stage
    board.update(0, 300, 1000)
    board.update(1, 200, 1000)
    assert board.steps_done() == 500 and board.rate() == pytest.approx(50.0)  # partial runs count
    assert board.steps_left() == 700 + 800 + 2000 and board.eta_s() == pytest.approx(3500 / 50)
    assert [a.text() for a in board.active()] == ["a 300/1000", "b 200/1000"]
    clock.now += 10  # 20 s
    board.finish(0)  # done: all its steps, whatever it last reported
    assert board.done == 1 and board.rate() == pytest.approx((1000 + 200) / 20)
    assert board.eta_s() == pytest.approx((800 + 2000) / 60)
    assert not board.update(0, 999, 1000)  # a late report of a finished run changes nothing
    assert not board.update(7, 1, 1000)  # nor one of no run of the stage
    board.update(2, 5000, 2000)  # steps beyond the total are the total
    assert board.steps[0] == 1000 and board.steps[2] == 2000
    board.finish(1, ok=False)  # failed at 200: its steps count for the rate, it has none left
    board.update(2, 500, 2000)  # steps never go back
    assert board.steps_done() == 1000 + 200 + 2000 and board.steps_left() == 0 and board.eta_s() == 0
    assert board.active() == [ActiveRun("c", 2000, 2000)]


def test_the_status_line_lists_the_active_runs_and_shortens_to_fit():
    active = [ActiveRun(f"graphirl on xarm/reach seed {s}", 1000 * s, 6000) for s in range(4)]
    line = status_line("run", 3, 12, active[:2], 512.3, 250.0)
    assert line == ("[run 3/12] 2 active: graphirl on xarm/reach seed 0 0/6000, graphirl on xarm/reach seed 1 "
                    "1000/6000 | 512 env steps/s | ETA 4m10s")
    assert status_line("run", 0, 4, [], None, None) == "[run 0/4] 0 active | ? env steps/s | ETA ?"
    short = status_line("run", 3, 12, active, 512.3, 250.0, width=100)
    assert len(short) <= 100 and short.endswith("| 512 env steps/s | ETA 4m10s")
    assert "seed 0 0/6000, +3 more |" in short
    assert status_line("run", 0, 4, active, None, None, most=1).count("+3 more") == 1


# --- updates from the executors ----------------------------------------------------------------------------


def test_the_serial_executor_reports_a_runs_steps_while_it_trains(tmp_path):
    proto = toy(tmp_path, seeds=2)
    labels = [r.label() for r in proto.expand("smoke")]
    seen: list[Progress] = []
    summary = run_protocol(proto, "smoke", tmp_path / "out", SerialExecutor(), progress=seen.append, live=True,
                           measure=())
    assert summary.finished == 2 and not summary.failures
    runs = [p for p in seen if p.stage == "run"]
    finished = [i for i, p in enumerate(runs) if p.event == "finished"]
    assert [runs[i].label for i in finished] == labels and [runs[i].done for i in finished] == [1, 2]
    before_first = runs[:finished[0]]
    assert before_first and all(p.event == "update" and p.done == 0 and p.total == 2 for p in before_first)
    assert before_first[0].active == (ActiveRun(labels[0], 0, 300),)  # training start: 0 of its 300 steps
    assert before_first[0].eta_s is None and before_first[0].rate is None  # nothing measured yet
    assert before_first[-1].active == (ActiveRun(labels[0], 300, 300),) and before_first[-1].rate > 0
    assert before_first[-1].steps_done == 300 and before_first[-1].steps_total == 600
    first = runs[finished[0]]
    assert first.active == () and first.rate > 0 and first.eta_s == pytest.approx(300 / first.rate, rel=1e-2)
    assert any(p.event == "update" and p.active and p.active[0].label == labels[1] for p in runs[finished[0]:])
    assert runs[-1].event == "finished" and runs[-1].eta_s == 0
    assert all(p.event == "finished" for p in seen if p.stage != "run")  # other stages: finished items only


def test_without_live_only_finished_items_are_reported_and_an_executor_without_progress_still_runs(tmp_path):
    class Old(Executor):  # an executor written before map had a progress parameter
        def map(self, kind, items, cache):
            yield from SerialExecutor().map(kind, items, cache)

    proto = toy(tmp_path, total_steps=200)
    seen: list[Progress] = []
    summary = run_protocol(proto, "smoke", tmp_path / "a", Old(), progress=seen.append, live=True, measure=())
    assert summary.finished == 1 and not summary.failures
    [run] = [p for p in seen if p.stage == "run"]
    assert run.event == "finished" and run.rate > 0 and run.eta_s == 0  # the board saw the run finish
    plain: list[Progress] = []
    run_protocol(proto, "smoke", tmp_path / "b", SerialExecutor(), progress=plain.append, measure=())
    assert [p.event for p in plain] == ["finished", "finished"]  # the fit and the run, as before live progress


def test_a_progress_callback_that_fails_does_not_fail_the_runs(tmp_path):
    def broken(p: Progress) -> None:
        if p.event == "update":
            raise RuntimeError("the display broke")

    with pytest.warns(RuntimeWarning, match="no more live progress for this stage: RuntimeError: the display"):
        summary = run_protocol(toy(tmp_path, seeds=2, total_steps=200), "smoke", tmp_path / "out",
                               SerialExecutor(), progress=broken, live=True, measure=())
    assert summary.finished == 2 and not summary.failures


# --- the renderer ------------------------------------------------------------------------------------------


def progress(event: str, done: int = 0, active=(), label: str = "", rate=None, eta=None) -> Progress:
    return Progress("run", done, 2, 12.0, eta, label, event=event, active=tuple(active), rate=rate)


A0, A1 = ActiveRun("env_reward on toy/reach seed 0", 100, 300), ActiveRun("env_reward on toy/reach seed 1", 0, 300)


def test_on_a_terminal_one_status_line_is_rewritten_under_the_finished_items(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    term = Terminal()
    printer = ProgressPrinter(term)
    assert printer.tty
    printer(Progress("fit", 1, 1, 1.0, 0.0, "fit env_reward"))
    printer(progress("update", active=[A0, A1]))
    printer(progress("update", active=[A0, A1], rate=50.0, eta=10.0))
    printer(progress("finished", done=1, active=[A1], label="env_reward on toy/reach seed 0", rate=50.0, eta=6.0))
    printer.close()
    clear = "\r\033[K"
    assert term.getvalue() == (
        "[fit 1/1] fit env_reward done; elapsed 0m01s, ETA 0m00s\n"
        f"{clear}[run 0/2] 2 active: {A0.text()}, {A1.text()} | ? env steps/s | ETA ?"
        f"{clear}[run 0/2] 2 active: {A0.text()}, {A1.text()} | 50 env steps/s | ETA 0m10s"
        f"{clear}[run 1/2] env_reward on toy/reach seed 0 done; elapsed 0m12s, ETA 0m06s\n"
        f"{clear}[run 1/2] 1 active: {A1.text()} | 50 env steps/s | ETA 0m06s"  # redrawn under it
        f"{clear}")  # close(): nothing left on the line


def test_on_a_log_a_status_line_comes_at_most_every_interval_with_every_finished_item():
    log, clock = io.StringIO(), Clock()
    printer = ProgressPrinter(log, every_s=60.0, clock=clock)
    assert not printer.tty
    for t in range(0, 150, 2):
        clock.now = 100.0 + t
        printer(progress("update", active=[A0], rate=20.0, eta=30.0))
        if t == 70:
            printer(progress("finished", done=1, label="env_reward on toy/reach seed 1"))
    printer.close()
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue() and "\033" not in log.getvalue()
    status = f"[run 0/2] 1 active: {A0.text()} | 20 env steps/s | ETA 0m30s"
    assert lines == [status, "[run 1/2] env_reward on toy/reach seed 1 done; elapsed 0m12s, ETA ?", status]


# --- Ray ---------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_executor():
    """One local Ray for this module's tests (its workers find tests.toy_task through PYTHONPATH)."""
    pytest.importorskip("ray")
    from irlbench.protocols.runner import RayExecutor

    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", os.pathsep.join(p for p in (os.environ.get("PYTHONPATH"), str(ROOT)) if p))
        ex = RayExecutor(num_cpus=2, setup_hook="tests.toy_task.register")
        try:
            yield ex
        finally:
            ex.close()


def test_a_ray_worker_reports_its_runs_steps_while_it_trains(tmp_path, ray_executor):
    proto = toy(tmp_path, total_steps=1000)
    [label] = [r.label() for r in proto.expand("smoke")]
    seen: list[Progress] = []
    summary = run_protocol(proto, "smoke", tmp_path / "out", ray_executor, progress=seen.append, live=True,
                           measure=())
    assert summary.finished == 1 and not summary.failures
    runs = [p for p in seen if p.stage == "run"]
    assert runs[-1].event == "finished" and runs[-1].label == label
    updates = runs[:-1]
    assert updates and all(p.event == "update" and p.done == 0 for p in updates)  # all while it trained
    assert all(p.active[0].label == label and p.active[0].total == 1000 for p in updates if p.active)
    assert any(p.active for p in updates)


def test_a_dead_progress_actor_does_not_fail_the_runs(tmp_path, ray_executor):
    import ray

    ray.kill(ray_executor._mailbox())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        seen: list[Progress] = []
        summary = run_protocol(toy(tmp_path, total_steps=1000), "smoke", tmp_path / "out", ray_executor,
                               progress=seen.append, live=True, measure=())
    assert summary.finished == 1 and not summary.failures
    assert [p.event for p in seen if p.stage == "run"] == ["finished"]
    assert any("live progress stopped" in str(w.message) for w in caught)
