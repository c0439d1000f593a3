"""`irlbench plan`: exact counts from the protocol's own expansion, the cost arithmetic, and the speeds cache."""

from __future__ import annotations

import json
import warnings

import pytest

from irlbench.cli import main
from irlbench.protocols import plan as P
from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.runner import SerialExecutor, run_protocol
from irlbench.protocols.spec import RLConfig, RunResult, rl_config
from tests.toy_task import on_sb3, tiny_graphirl, toy_protocol

# Evaluations at 0, 100, 200 and at the end (250): total_steps is not a multiple of eval_every on purpose.
TOY = on_sb3(toy_protocol("toyplan", ["env_reward", "graphirl"], seeds=2, total_steps=250, eval_every=100,
                          tail=tiny_graphirl(20)).replace("version = 1\n", 'version = 1\nreward_seeds = "per_seed"\n'))


@pytest.fixture
def toy(tmp_path):
    path = tmp_path / "toyplan.toml"
    path.write_text(TOY)
    return path


class RecordingExecutor(SerialExecutor):
    """The serial executor, keeping every item each stage was given."""

    def __init__(self):
        self.items: dict[str, list] = {}

    def map(self, kind, items, cache, progress=None):
        self.items.setdefault(kind, []).extend(items)
        yield from super().map(kind, items, cache, progress)


def test_counts_are_what_the_runner_does(toy, tmp_path):
    proto = load_protocol(toy)
    p = P.plan(proto, "smoke")
    executor = RecordingExecutor()
    summary = run_protocol(proto, "smoke", tmp_path / "out", executor, measure=())
    assert not summary.failures
    runs = proto.expand("smoke")
    assert p.total.runs == len(executor.items["run"]) == len(runs) == 4
    assert p.total.fits == len(executor.items["fit"]) == 4  # per-seed fits: 2 graphirl + 2 env_reward
    assert p.total.demo_sets == len(executor.items["demos"]) == 1
    assert p.total.demo_episodes == sum(q.n for q in executor.items["demos"])
    assert p.total.env_steps == sum(r.rl.total_steps for r in runs) == 1000
    assert p.total.fit_iterations == 2 * 20
    results = [RunResult.load(f) for f in sorted(summary.folder.glob("runs/*.json"))]
    assert all(len(r.curve) == P.evaluations(runs[0].rl) == 4 for r in results)
    assert p.total.eval_episodes == 4 * 4 * 2 and p.total.eval_steps == p.total.eval_episodes * 25
    assert [m for _, m in p.cells] == ["env_reward", "graphirl"]
    assert [c.fits for c in p.cells.values()] == [2, 2] and p.cells[(runs[0].task, "env_reward")].demo_sets == 0


def test_builtin_protocol_counts_come_from_its_expansion():
    proto = load_protocol("fig14")
    p = P.plan(proto, "smoke")
    runs = proto.expand("smoke")
    assert p.total.runs == len(runs) and p.total.fits == len({r.fit.key for r in runs})
    assert p.total.env_steps == sum(r.rl.total_steps for r in runs)
    assert p.total.updates == sum(P.sac_updates(r.rl) for r in runs)
    assert sum(c.runs for c in p.cells.values()) == len(runs) and len(p.cells) == 12
    assert p.total.demo_sets == len({q.recipe() for r in runs if r.demos for q in r.demos.requests()})
    assert p.measurements and sum(p.measurements.values()) > 0


def test_sac_updates_follow_the_engine_schedule():
    # The engine's own test counts 25 + 29 updates for this config (test_rl_engine.py).
    rl = RLConfig(total_steps=120, eval_every=120, eval_episodes=1, learning_starts=60, initial_updates=25)
    assert P.sac_updates(rl) == 25 + 29
    assert P.sac_updates(RLConfig(total_steps=50, eval_every=50, eval_episodes=1, learning_starts=60)) == 0
    xirl = rl_config("xirl", total_steps=10_000, eval_every=5000, eval_episodes=1)  # one per step after 5000
    assert P.sac_updates(xirl) == 5000
    assert P.evaluations(xirl) == 3 and P.evaluations(rl) == 2


def _rates(pricing, speed=100.0):
    values = {"fit": {"fit_iter_s": 0.5, "reward_s": 0.001}, "sac": {"update_s": 0.01, "step_s": 0.002},
              "render": {"render_s": 0.003, "env_step_s": 0.001}, "demo": {"episode_s": 2.0}}
    return {k: {"kind": b.kind, "about": b.about, "speed_ref": speed, **values[b.kind]}
            for k, b in pricing.benches.items()}


def test_cost_is_count_times_rate(toy):
    p = P.plan(load_protocol(toy), "smoke")
    pricing = P.needed_benches(p)
    assert sorted(b.kind for b in pricing.benches.values()) == ["demo", "fit", "sac"]  # graphirl renders nothing
    e = P.estimate(p, pricing, _rates(pricing), workers=2, calibration={"notes_reference_speed": 200.0})
    demo_s = p.total.demo_episodes * 2.0
    fit_s = 2 * 20 * 0.5
    eval_steps = 4 * 2 * 25  # per run
    env_run = (250 + eval_steps) * 0.002 + P.sac_updates(p.runs[0].rl) * 0.01
    graphirl_run = env_run + (250 + eval_steps) * 0.001  # its reward call each step
    assert e.total.demos == pytest.approx(demo_s)
    assert e.total.fits == pytest.approx(fit_s)
    assert e.total.rl + e.total.eval == pytest.approx(2 * env_run + 2 * graphirl_run)
    assert e.total.notes == pytest.approx(e.total.total / 2)  # measured at 100, the notes' machine does 200
    # Stages one after the other, each on 2 workers: 1 demo set; 2 fits side by side; 4 runs, 2 per worker.
    assert e.wall_s == pytest.approx(demo_s + fit_s / 2 + env_run + graphirl_run)
    text = P.format_estimate(e)
    assert "total" in text and "no GPU measured" in text and "assumptions:" in text
    doc = e.to_json()
    assert doc["core_hours"] == pytest.approx(e.total.total / 3600) and doc["gpu_hours"] is None


def test_the_plan_counts_what_out_holds_and_prices_the_rest_at_the_measured_ratio(toy, tmp_path):
    proto = load_protocol(toy)
    out = tmp_path / "out"
    summary = run_protocol(proto, "smoke", out, SerialExecutor(), seeds=[0], measure=())  # half the grid
    assert summary.finished == 2 and not summary.failures
    p = P.plan(proto, "smoke")
    pricing = P.needed_benches(p)
    e = P.estimate(p, pricing, _rates(pricing), workers=1)
    f = P.so_far(e, out)
    demos, fits, runs = (f.stages[k] for k in ("demos", "fits", "runs"))
    assert (demos.done, demos.total, fits.done, fits.total, runs.done, runs.total) == (1, 1, 1, 2, 2, 4)
    records = [RunResult.load(r) for r in sorted(summary.folder.glob("runs/*.json"))]
    measured = sum(r.timings["rl_s"] + r.timings["eval_s"] for r in records)
    priced = sum(e.items["runs"][r.run_id] for r in records)
    assert runs.ratio == pytest.approx(measured / priced) and fits.ratio == pytest.approx(fits.measured_s / 10.0)
    assert sorted(runs.left_s) == sorted(e.items["runs"][r.run_id] for r in p.runs if r.fit_seed == 1)
    core, wall = f.left(scaled=False)
    core_k, _ = f.left(scaled=True)
    assert core == wall == pytest.approx(sum(runs.left_s) + 10.0)  # one worker: the other seed's fit and 2 runs
    assert core_k == pytest.approx(runs.ratio * sum(runs.left_s) + fits.ratio * 10.0)
    text = "\n".join(P.format_so_far(f, e.rates))
    assert "1 of 1 demo sets, 1 of 2 fits, 2 of 4 runs" in text and f"runs: took {runs.ratio:.2f}x" in text
    # A corrupt record is not done (the runner redoes it); another protocol's same runs can be copied.
    (summary.folder / "runs" / f"{records[0].run_id}.json").write_text("{")
    assert P.so_far(e, out).stages["runs"].done == 1
    twin = P.plan(load_protocol(_write(tmp_path / "twin.toml", TOY.replace('"toyplan"', '"toytwin"'))), "smoke")
    t = P.so_far(P.estimate(twin, P.needed_benches(twin), _rates(P.needed_benches(twin)), workers=1), out)
    assert (t.stages["runs"].done, t.reusable) == (1, 1)
    assert "left: nothing" not in text and "1 run(s) another protocol's" in "\n".join(P.format_so_far(t, e.rates))


def _write(path, text):
    path.write_text(text)
    return path


def test_gpu_hours_come_from_rates_timed_on_a_gpu(toy, tmp_path):
    p = P.plan(load_protocol(toy), "smoke")
    pricing = P.needed_benches(p)
    rates = _rates(pricing)
    assert P.gpu_estimate(p, pricing, rates, {}, 1.0, 0.25)[2].startswith("no GPU measured")
    # The device check's rates: a fit iteration 10x and an update 5x faster, the loop step as on the CPU.
    gpu = {k: {**r, "gpu": "H100", **({"fit_iter_s": 0.05} if r["kind"] == "fit" else {}),
               **({"update_s": 0.002} if r["kind"] == "sac" else {})}
           for k, r in rates.items() if r["kind"] in ("fit", "sac")}
    fits_h, runs_h, line = P.gpu_estimate(p, pricing, rates, gpu, 1.0, 0.25)
    assert fits_h == pytest.approx(2 * 20 * 0.05)
    eval_steps = 4 * 2 * 25
    env_run = (250 + eval_steps) * 0.002 + P.sac_updates(p.runs[0].rl) * 0.002
    graphirl_run = env_run + (250 + eval_steps) * 0.001
    assert runs_h == pytest.approx(0.25 * (2 * env_run + 2 * graphirl_run))
    assert "measured on H100" in line and "1 of 1" not in line and "2 of 2 timed on a GPU" in line
    # Through the speeds file, as the device check stores them and `irlbench plan` reads them.
    P.write_speeds(P.speeds_path(tmp_path), {**rates, **{P.GPU_PREFIX + k: r for k, r in gpu.items()}})
    e = P.plan_protocol(load_protocol(toy), "smoke", tmp_path, workers=2)
    assert e.measured == 0 and "measured on H100" in P.format_estimate(e)
    assert e.to_json()["gpu_hours"] == pytest.approx((fits_h + runs_h) / 3600)


def test_makespan_puts_the_longest_first():
    assert P.makespan([3, 3, 2, 2, 2], 2) == 7
    assert P.makespan([5, 1], 4) == 5 and P.makespan([], 3) == 0


def test_rates_are_cached_and_remeasured_on_request(toy, tmp_path):
    p = P.plan(load_protocol(toy), "smoke")
    pricing = P.needed_benches(p)
    calls = []

    def fake(benches, progress=None):
        calls.append(len(list(benches)))
        return _rates(pricing)

    path = P.speeds_path(tmp_path)
    rates, n = P.load_or_measure(pricing, path, measure_fn=fake)
    assert n == len(pricing.benches) and calls == [n]
    again, n2 = P.load_or_measure(pricing, path, measure_fn=fake)
    assert n2 == 0 and calls == [n] and again == rates
    _, n3 = P.load_or_measure(pricing, path, remeasure=True, measure_fn=fake)
    assert n3 == n and calls == [n, n]


def test_a_corrupt_speeds_file_is_a_warning_and_measured_again(toy, tmp_path):
    pricing = P.needed_benches(P.plan(load_protocol(toy), "smoke"))
    path = P.speeds_path(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_text("{not json")
    with pytest.warns(RuntimeWarning, match="unreadable.*measuring again"):
        _, n = P.load_or_measure(pricing, path, measure_fn=lambda b, progress=None: _rates(pricing))
    assert n == len(pricing.benches)
    assert json.loads(path.read_text())["format"] == P.SPEEDS_FORMAT  # rewritten whole


def test_real_micro_benchmarks_of_the_toy_protocol(toy, tmp_path):
    """Each timer runs and gives positive rates, with the reference speed."""
    pricing = P.needed_benches(P.plan(load_protocol(toy), "smoke"))
    seen = []
    rates = P.measure(pricing.benches.values(), progress=lambda done, total, what: seen.append((done, total)))
    assert seen[-1] == (len(pricing.benches), len(pricing.benches))
    for r in rates.values():
        assert r["speed_ref"] > 0 and r["bench_s"] < 20
        assert all(r[k] >= 0 for k in ("fit_iter_s", "reward_s", "update_s", "step_s", "episode_s") if k in r)
    assert any(r.get("fit_iter_s", 0) > 0 for r in rates.values())
    assert any(r.get("update_s", 0) > 0 for r in rates.values())


def test_cli_prints_the_totals_and_writes_json(toy, tmp_path, monkeypatch, capsys):
    pricing = P.needed_benches(P.plan(load_protocol(toy), "smoke"))
    monkeypatch.setattr(P, "measure", lambda benches, progress=None: _rates(pricing))
    out, js = tmp_path / "out", tmp_path / "plan.json"
    assert main(["plan", str(toy), "--profile", "smoke", "--out", str(out), "--workers", "2", "--json", str(js)]) == 0
    text = capsys.readouterr().out
    assert "totals: 4 runs, 4 fits" in text and "wall hours on 2 worker(s)" in text and "core-hours" in text
    assert json.loads(js.read_text())["total"]["runs"] == 4
    assert P.speeds_path(out).exists()


def test_cli_names_a_bad_protocol_or_profile(toy, tmp_path, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(["plan", "fig99", "--out", str(tmp_path)]) == 2
        assert "unknown protocol 'fig99'" in capsys.readouterr().err
        assert main(["plan", str(toy), "--profile", "paper", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert "paper" in err and "smoke" in err
        assert main(["plan", str(toy), "--workers", "0", "--out", str(tmp_path)]) == 2
        assert "--workers must be at least 1" in capsys.readouterr().err
