"""Ray as a user meets it: a cluster someone else started on the machine, a dead one's address file, addresses
that nobody answers, Ray Client, a worker killed mid-run, and SIGTERM to the driver."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import RayExecutor, SerialExecutor, run_protocol
from irlbench.tasks.errors import ConfigError
from tests.sigterm import DUMPS, sigterm_after_fit
from tests.toy_task import on_sb3, tiny_graphirl, toy_protocol

from .test_protocol import write

ray = pytest.importorskip("ray")

ROOT = Path(__file__).resolve().parents[2]
KILL_MARKER = "IRLBENCH_TEST_KILL_MARKER"
# `irlbench` as a user runs it, knowing the toy task (as it would an installed outside task).
DRIVER = ("import sys; from tests.toy_task import register; register(); from irlbench.cli import main; "
          "sys.exit(main(sys.argv[1:]))")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _pgrep(*args: str) -> list[int]:
    return [int(p) for p in subprocess.run(["pgrep", *args], capture_output=True, text=True).stdout.split()]


def ray_pids(marker: str) -> list[int]:
    """Processes whose command line names ``marker`` (a temp dir no other Ray uses), and their children (Ray's
    workers rename themselves ``ray::IDLE``)."""
    pids, todo = [], [p for p in _pgrep("-f", marker) if p != os.getpid()]
    while todo:
        pid = todo.pop()
        if pid not in pids:
            pids.append(pid)
            todo += _pgrep("-P", str(pid))
    return pids


def kill_pids(marker: str) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in ray_pids(marker):
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        time.sleep(0.5)


@pytest.fixture
def ray_tmpdir(monkeypatch) -> Iterator[Path]:
    """A Ray temp root of this test's own (as ``RAY_TMPDIR``), short enough for Ray's socket paths (107 bytes),
    and any Ray process left in it ended by pid."""
    root = Path(tempfile.mkdtemp(prefix="irlray", dir="/tmp"))
    monkeypatch.setenv("RAY_TMPDIR", str(root))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    # Ray's workers are new processes: they find tests.toy_task through PYTHONPATH, inherited from here.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(p for p in (os.environ.get("PYTHONPATH"), str(ROOT)) if p))
    yield root
    if ray.is_initialized():
        ray.shutdown()
    kill_pids(str(root))
    shutil.rmtree(root, ignore_errors=True)


@pytest.fixture
def foreign_head(ray_tmpdir) -> Iterator[dict]:
    """A one-CPU Ray head started with `ray start`, as another user of the machine would (it writes the address
    file a bare ray.init follows), with Ray Client on its own port."""
    gcs, client = free_port(), free_port()
    temp = ray_tmpdir / "ray"
    cmd = [str(Path(sys.executable).with_name("ray")), "start", "--head", "--port", str(gcs), "--num-cpus", "1",
           "--ray-client-server-port", str(client), "--include-dashboard=false", "--disable-usage-stats",
           "--temp-dir", str(temp)]
    started = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=os.environ.copy())
    assert started.returncode == 0, started.stdout + started.stderr
    assert (temp / "ray_current_cluster").exists()
    yield {"gcs": f"127.0.0.1:{gcs}", "client": f"ray://127.0.0.1:{client}", "temp": temp}


def _gcs_port() -> int:
    return int(ray.get_runtime_context().gcs_address.rsplit(":", 1)[1])


def test_without_an_address_irlbench_starts_its_own_ray_beside_a_cluster_someone_started(foreign_head):
    ex = RayExecutor(num_cpus=2)  # a bare ray.init joined the head above and refused num_cpus
    try:
        assert ex.parallelism == 2  # ours: the head has 1 CPU
        assert _gcs_port() != int(foreign_head["gcs"].rsplit(":", 1)[1])
    finally:
        ex.close()


def test_a_dead_clusters_address_file_is_not_followed(ray_tmpdir):
    # What a killed head leaves behind: its address file, pointing at a port nobody answers.
    (ray_tmpdir / "ray").mkdir()
    (ray_tmpdir / "ray" / "ray_current_cluster").write_text(f"127.0.0.1:{free_port()}")
    ex = RayExecutor(num_cpus=1)
    try:
        assert ex.parallelism == 1
    finally:
        ex.close()


def test_an_address_nobody_answers_fails_fast_naming_it(tmp_path):
    address = f"127.0.0.1:{free_port()}"
    proto = write(tmp_path, toy_protocol("toy", ["env_reward"]))
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("RAY_ADDRESS", None)
    t0 = time.monotonic()
    try:
        done = subprocess.run([sys.executable, "-c", DRIVER, "run", str(proto), "--address", address, "--out",
                               str(tmp_path / "out")], cwd=ROOT, env=env, capture_output=True, text=True,
                              timeout=90)
    except subprocess.TimeoutExpired:
        pytest.fail(f"irlbench run --address {address} (nothing listening) still waiting after 90 s")
    assert done.returncode == 2, done.stderr
    assert time.monotonic() - t0 < 60
    assert f"irlbench: error: no Ray cluster answers at {address}" in done.stderr
    assert "ray status" in done.stderr and "Traceback" not in done.stderr


def test_the_address_check_gives_up_within_its_timeout(monkeypatch):
    from irlbench.protocols import runner

    def never_answers(address, timeout):  # a firewalled host: the connect waits until the timeout
        time.sleep(timeout)
        raise TimeoutError("timed out")

    monkeypatch.setattr(socket, "create_connection", never_answers)
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match=r"no Ray cluster answers at ray://head:10001 \(TCP connect to "
                                          r"head:10001: timed out; gave up after at most 1 s\)"):
        runner._check_address("ray://head:10001", timeout_s=1.0)
    assert time.monotonic() - t0 < 2
    for bad in ("head", "http://head:8265", "head:port"):
        with pytest.raises(ConfigError, match="host:port"):
            runner._check_address(bad)


def test_a_ray_client_address_without_ray_client_says_what_to_install(monkeypatch):
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    monkeypatch.setitem(sys.modules, "grpc", None)  # as if the ray[client] extra were not installed
    with pytest.raises(ConfigError, match=r"--address ray://127.0.0.1:1 uses Ray Client.*pip install 'ray\[client\]'"):
        RayExecutor(address="ray://127.0.0.1:1")
    assert not ray.is_initialized()


@pytest.mark.slow
def test_a_ray_client_address_runs_a_protocol_on_the_cluster(foreign_head, tmp_path):
    fit = load_protocol(write(tmp_path, toy_protocol("toy", ["env_reward"]))).expand("smoke")[0].fit
    port = int(foreign_head["client"].rsplit(":", 1)[1])
    for _ in range(60):  # the head's Ray Client server starts a few seconds after `ray start` returns
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            time.sleep(0.5)
    for attempt in range(3):  # a head that has just started may refuse its first client sessions
        try:
            ex = RayExecutor(address=foreign_head["client"])
            break
        except ConfigError as e:
            if attempt == 2 or "Initialization failure from server" not in str(e):
                raise
            time.sleep(5)
    try:
        assert ex.parallelism == 1  # the head's CPUs
        # A stage that needs no task (a setup hook does not reach Ray Client's workers; installed tasks do).
        [(item, key, error)] = list(ex.map("fit", [fit], tmp_path / "cache"))
    finally:
        ex.close()
    assert error is None and key == fit.key


def die_in_a_run_once() -> None:
    """Worker setup hook: the toy task, and the first RL run to start SIGKILLs its own worker (``kill -9``)."""
    from irlbench.protocols import runner
    from tests.toy_task import register

    register()
    run = runner.execute_run

    def dying(spec, cache, on_eval=None):
        marker = os.environ[KILL_MARKER]
        try:
            os.rename(marker, marker + ".taken")  # atomic: exactly one run claims the kill
        except FileNotFoundError:
            return run(spec, cache, on_eval)
        os.kill(os.getpid(), signal.SIGKILL)

    runner.execute_run = dying


def _records(folder: Path) -> dict[str, dict]:
    """A protocol's run records without what differs between two runs of the same work (times, host, worker)."""
    keep = ("run_id", "spec", "curve", "reward_model", "final")
    timing = ("fit_seconds", "fit_speed_ref")  # the reward model's meta: how long its fit took here
    records = {}
    for p in sorted((folder / "runs").glob("*.json")):
        r = {k: v for k, v in json.loads(p.read_text()).items() if k in keep}
        records[p.stem] = {**r, "reward_model": {k: v for k, v in r["reward_model"].items() if k not in timing}}
    return records


def test_a_worker_killed_mid_run_is_retried_and_gives_the_undisturbed_records(ray_tmpdir, tmp_path, monkeypatch):
    marker = tmp_path / "kill-one-run"
    marker.touch()
    monkeypatch.setenv(KILL_MARKER, str(marker))
    proto = load_protocol(write(tmp_path, toy_protocol("toy", ["env_reward"], seeds=2, total_steps=200,
                                                       eval_every=100)))
    undisturbed = run_protocol(proto, "smoke", tmp_path / "serial", SerialExecutor(), measure=())
    ex = RayExecutor(num_cpus=2, setup_hook=f"{__name__}.die_in_a_run_once")  # default retries
    try:
        killed = run_protocol(proto, "smoke", tmp_path / "out", ex, measure=())
    finally:
        ex.close()
    assert (tmp_path / "kill-one-run.taken").exists()  # a worker did die mid-run (SIGKILL)
    assert killed.finished == 2 and not killed.failures, killed.failures
    assert _records(killed.folder) == _records(undisturbed.folder)


def test_with_no_retries_a_killed_worker_fails_its_run_saying_a_rerun_retries_it(ray_tmpdir, tmp_path,
                                                                                  monkeypatch):
    marker = tmp_path / "kill-one-run"
    marker.touch()
    monkeypatch.setenv(KILL_MARKER, str(marker))
    proto = load_protocol(write(tmp_path, toy_protocol("toy", ["env_reward"], seeds=2, total_steps=200,
                                                       eval_every=100)))
    ex = RayExecutor(num_cpus=2, setup_hook=f"{__name__}.die_in_a_run_once", retries=0)
    try:
        lines: list[str] = []
        first = run_protocol(proto, "smoke", tmp_path / "out", ex, progress=lambda p: lines.append(p.line()),
                             measure=())
        assert first.finished == 1 and len(first.failures) == 1, first.failures
        what, error = first.failures[0]
        assert what.startswith("run: env_reward on toy/reach")
        assert error.startswith("the Ray worker running it died (WorkerCrashedError")
        assert "rerun the same command to retry it: finished runs are kept" in error and "Traceback" not in error
        assert any("FAILED: the Ray worker running it died" in line for line in lines)
        again = run_protocol(proto, "smoke", tmp_path / "out", ex, measure=())  # the same command, rerun
    finally:
        ex.close()
    assert again.skipped == 1 and again.finished == 1 and not again.failures


def test_a_driver_killed_mid_protocol_resumes_with_nothing_lost_or_duplicated(ray_tmpdir, tmp_path):
    text = toy_protocol("toy", ["env_reward"], seeds=4, total_steps=600, eval_every=200)
    proto = write(tmp_path, text)
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    cmd = [sys.executable, "-c", DRIVER, "run", str(proto), "--workers", "1", "--out", str(out),
           "--setup-hook", "tests.toy_task.register"]
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    runs = out / "toy" / "smoke" / "runs"
    t0 = time.monotonic()
    while not list(runs.glob("*.json")) and time.monotonic() - t0 < 240 and proc.poll() is None:
        time.sleep(0.2)
    proc.kill()  # kill -9: no clean stop, its Ray left behind (the fixture ends it by pid)
    proc.wait()
    before = {p.name for p in runs.glob("*.json")}
    assert 1 <= len(before) < 4, before  # killed mid-protocol
    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr[-3000:]
    assert f"{4 - len(before)} runs finished, {len(before)} already done" in again.stdout, again.stdout
    undisturbed = run_protocol(load_protocol(proto), "smoke", tmp_path / "serial", SerialExecutor(), measure=())
    assert _records(out / "toy" / "smoke") == _records(undisturbed.folder)
    assert sorted(p.name for p in runs.iterdir()) == sorted(f"{r}.json" for r in _records(undisturbed.folder))


def test_sigterm_to_a_ray_run_stops_cleanly_and_shuts_its_ray_down(ray_tmpdir, tmp_path):
    proto = write(tmp_path, toy_protocol("toy", ["env_reward"], total_steps=20000, eval_every=10000))
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-c", DRIVER, "run", str(proto), "--workers", "1", "--out", str(out)],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _, stderr, _ = sigterm_after_fit(proc, watchdog_s=150)
    assert proc.returncode == 143, (proc.returncode, stderr)
    assert "irlbench: terminated (SIGTERM); finished runs are kept" in stderr
    assert f"rerun: irlbench run {proto} --profile smoke --out {out} --workers 1" in stderr
    for dump in DUMPS:
        assert dump not in stderr, stderr
    time.sleep(2.0)
    assert not ray_pids(str(ray_tmpdir)), "the driver left Ray processes running"


def _worker_niceness() -> int:
    return os.nice(0)


def test_a_local_rays_workers_run_as_nice_as_the_driver_unless_told(ray_tmpdir):
    base = os.nice(0)
    for nice, expected in ((None, base), (12, min(19, base + 12))):  # Ray's own default would be base + 15
        ex = RayExecutor(num_cpus=1, nice=nice)
        try:
            assert ray.get(ray.remote(_worker_niceness).remote()) == expected, nice
        finally:
            ex.close()
    assert "RAY_worker_niceness" not in os.environ or os.environ["RAY_worker_niceness"] != "12"
    with pytest.raises(ConfigError, match="nice must be between 0 and 19"):
        RayExecutor(num_cpus=1, nice=20)
    with pytest.raises(ConfigError, match="retries must be 0 or more"):
        RayExecutor(num_cpus=1, retries=-1)


def test_on_a_cluster_with_gpus_fits_and_runs_ask_for_shares_and_fall_back_to_the_cpu_without_cuda(
        ray_tmpdir, tmp_path):
    """A local Ray that declares one GPU (this machine has none: Ray schedules it, torch cannot use it): each
    fit asks for a whole GPU, each run for a quarter, and a task given one that torch cannot use warns and
    trains on the CPU, with the numbers of a CPU run."""
    import torch

    if torch.cuda.is_available():
        pytest.skip("a machine with CUDA runs the device check script instead")
    text = on_sb3(toy_protocol("toy", ["env_reward", "graphirl"], seeds=2, total_steps=200, eval_every=100,
                               tail=tiny_graphirl(10)))
    proto = load_protocol(write(tmp_path, text))
    cpu = run_protocol(proto, "smoke", tmp_path / "serial", SerialExecutor(), measure=())
    ex = RayExecutor(num_cpus=2, num_gpus=1, setup_hook="tests.toy_task.register")
    try:
        assert ex.gpus == {"fit": 1.0, "run": 0.25}
        gpu = run_protocol(proto, "smoke", tmp_path / "ray", ex, measure=())
    finally:
        ex.close()
    assert gpu.finished == 4 and not gpu.failures, gpu.failures
    records = [json.loads(p.read_text()) for p in sorted((gpu.folder / "runs").glob("*.json"))]
    assert all(r["worker"]["gpus"] == ["0"] for r in records)  # each run held a share of the one GPU
    assert _records(gpu.folder) == _records(cpu.folder)  # and, without CUDA, trained on the CPU


def test_gpu_shares_are_checked_against_the_cluster():
    from irlbench.protocols.runner import _gpu_shares

    assert _gpu_shares(0, None, None) == {"fit": 0.0, "run": 0.0}  # a CPU machine: unchanged
    assert _gpu_shares(2, None, 0.5) == {"fit": 1.0, "run": 0.5}
    assert _gpu_shares(1, 0, 0) == {"fit": 0.0, "run": 0.0}  # GPUs there, kept off them
    with pytest.raises(ConfigError, match="--gpus-per-run 0.25 asks for a GPU, but the Ray cluster has none"):
        _gpu_shares(0, None, 0.25)
    with pytest.raises(ConfigError, match="--gpus-per-fit -1 is not between 0"):
        _gpu_shares(1, -1, None)


def test_the_worker_device_follows_its_gpu_share(monkeypatch):
    import torch

    from irlbench.protocols import device

    monkeypatch.delenv(device.DEVICE_ENV, raising=False)
    assert device.worker_device(0.0) == "cpu"
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert device.worker_device(0.25) == "cuda"
    monkeypatch.setenv(device.DEVICE_ENV, "cuda")
    assert device.worker_device(0.0) == "cuda"  # outside Ray, when asked
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    with pytest.warns(RuntimeWarning, match="torch sees no CUDA device"):
        assert device.worker_device(0.5) == "cpu"
    monkeypatch.setenv(device.DEVICE_ENV, "tpu")
    with pytest.warns(RuntimeWarning, match="neither cpu nor cuda"):
        assert device.worker_device(0.0) == "cpu"
    env: dict[str, str] = {}
    monkeypatch.setattr(os, "environ", env)
    device.prepare_jax("cuda", 0.25)
    assert env == {"XLA_PYTHON_CLIENT_MEM_FRACTION": "0.23"}
    device.prepare_jax("cpu", 0.0)
    assert env["JAX_PLATFORMS"] == "cpu"


class _FakeRay:
    """What ``RayExecutor._lost_node`` asks Ray: the mailbox's answer and the cluster's nodes, which die after
    ``dies_after`` calls of ``nodes()`` (Ray's health checks notice a lost node some seconds after its worker)."""

    def __init__(self, placement, dies_after: int | None):
        self.placement, self.dies_after, self.calls = placement, dies_after, 0

    def get(self, answer, timeout=None):
        return answer

    def nodes(self):
        self.calls += 1
        alive = self.dies_after is None or self.calls <= self.dies_after
        return [{"NodeID": "ab" * 28, "Alive": alive, "NodeManagerAddress": "10.0.0.7"}]


class _FakeMailbox:
    def __init__(self, placed):
        self.placement = type("Method", (), {"remote": staticmethod(lambda key: placed.get(key))})


def test_a_crashed_worker_whose_node_dies_after_its_error_is_still_named_with_its_node(monkeypatch):
    from irlbench.protocols import runner

    monkeypatch.setattr(runner.time, "sleep", lambda s: None)
    executor = object.__new__(RayExecutor)
    where = ("10.0.0.7", "ab" * 28)
    mailbox = _FakeMailbox({(1, 0): where})
    executor._ray = _FakeRay(where, dies_after=2)  # the crash came back before Ray declared the node dead
    assert executor._lost_node(mailbox, (1, 0)) == where
    crash = RuntimeError("The worker died unexpectedly")  # no "Node IP ..., node ID ..." in Ray's message
    text = runner._describe_lost(crash, 0, where)
    assert f"its node 10.0.0.7 (id {'ab' * 6}) was lost" in text
    assert runner.lost_nodes([("run: x seed 0", text)]) == {f"10.0.0.7 (id {'ab' * 6})": ["run: x seed 0"]}
    # A node that stays alive: the worker's own crash (killed, out of memory), no node named; nor where the
    # mailbox never heard from the item.
    monkeypatch.setattr(RayExecutor, "NODE_DEATH_S", 0.0)
    executor._ray = _FakeRay(where, dies_after=None)
    assert executor._lost_node(mailbox, (1, 0)) is None
    assert executor._lost_node(mailbox, (1, 5)) is None and executor._lost_node(None, (1, 0)) is None
    assert "killed, out of memory, or its node lost" in runner._describe_lost(crash, 0, None)


def test_a_dead_workers_error_that_names_its_node_or_an_oom_kill_is_reported_without_waiting_on_ray(monkeypatch):
    asked = []
    lost = ("10.0.0.9", "cd" * 28)
    monkeypatch.setattr(RayExecutor, "_lost_node", lambda self, mailbox, key: asked.append(key) or lost)
    executor = object.__new__(RayExecutor)
    executor.retries = 0
    named = RuntimeError(f"The worker died. Node IP: 10.0.0.7, node ID: {'ab' * 28}")
    assert f"its node 10.0.0.7 (id {'ab' * 6}) was lost" in executor._describe_lost_worker(named, object(), (1, 0))
    oom = type("OutOfMemoryError", (RuntimeError,), {})("Task was killed due to the node running low on memory")
    assert "out of memory" in executor._describe_lost_worker(oom, object(), (1, 1))
    assert asked == []  # neither waited up to NODE_DEATH_S for Ray to declare a node dead
    bare = RuntimeError("The worker died unexpectedly")
    assert f"its node 10.0.0.9 (id {'cd' * 6}) was lost" in executor._describe_lost_worker(bare, object(), (1, 2))
    assert asked == [(1, 2)]


class _PlacingMailbox:
    """A mailbox whose ``place`` answers with ``ack`` (what ``ray.get`` is then asked for) and logs to ``events``."""

    def __init__(self, events: list, ack: object):
        self.place = type("Method", (), {"remote": staticmethod(lambda key, ip, node: events.append(
            ("sent", key, ip)) or ack)})
        self.report = type("Method", (), {"remote": staticmethod(lambda key, done, total: None)})


def test_a_worker_starts_its_item_only_once_the_mailbox_has_its_node(monkeypatch):
    """Sent fire-and-forget, the placement could still be in flight when the node is lost (the slow cluster test
    saw it: the lost run went unnamed), so the worker waits for the mailbox's answer, bounded, then starts."""
    import ray

    from irlbench.protocols import runner

    events: list = []
    ack = object()

    def get(ref, timeout=None):
        assert ref is ack
        events.append(("acked", timeout))
        if timed_out:
            raise ray.exceptions.GetTimeoutError("the mailbox did not answer")

    monkeypatch.setattr(ray, "get", get)
    monkeypatch.setattr(runner, "_this_node", lambda: ("10.0.0.7", "ab" * 28))
    monkeypatch.setattr(runner, "_worker", lambda kind, item, where: events.append(("work", item)) or "made")
    timed_out = False
    done = runner._ray_worker("fit", "item", "/nowhere", mailbox=_PlacingMailbox(events, ack), key=(1, 0))
    assert done.result == "made"
    assert events == [("sent", (1, 0), "10.0.0.7"), ("acked", runner.PLACE_TIMEOUT_S), ("work", "item")]
    # A mailbox that does not answer in time: a warning that a lost node would go unnamed, and the item runs.
    events.clear()
    timed_out = True
    with pytest.warns(RuntimeWarning, match="a lost node goes unnamed"):
        done = runner._ray_worker("fit", "item", "/nowhere", mailbox=_PlacingMailbox(events, ack), key=(1, 1))
    assert done.result == "made" and events[-1] == ("work", "item")
