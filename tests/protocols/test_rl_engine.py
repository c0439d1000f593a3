"""The RL engine: named SAC settings, the two backends (sbx, sb3) with the reference's temperature and initial
burst, protocol files that choose them, and the errors for a backend that is unknown or not installed."""

from __future__ import annotations

import dataclasses
import os
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from irlbench.protocols.protocol import load_protocol
from irlbench.protocols.spec import BACKENDS, RL_FIELDS_ADDED, SAC_SETTINGS, RLConfig, RunSpec, rl_config
from irlbench.tasks.errors import ConfigError, UnknownNameError
from tests.protocols.test_rl import CountingModel, make_env
from tests.toy_task import toy_protocol

TOY = toy_protocol("toy", ["env_reward"], seeds=1, total_steps=120, eval_every=120)


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "toy.toml"
    p.write_text(text)
    return p


def test_defaults_are_the_reference_sacv2_settings():
    rl = RLConfig(total_steps=10, eval_every=10, eval_episodes=1)
    assert (rl.learning_rate, rl.batch_size, rl.tau, rl.train_freq, rl.gradient_steps) == (1e-3, 128, 0.01, 2, 1)
    assert (rl.ent_coef_init, rl.ent_lr, rl.ent_beta1, rl.initial_updates) == (0.1, 1e-4, 0.5, 500)
    assert (rl.buffer_size, rl.gamma, rl.learning_starts, rl.net_arch) == (500_000, 0.99, 1000, (128, 128))
    assert rl.backend == "sbx" and rl.settings == "sacv2"
    x = rl_config("xirl", total_steps=10, eval_every=10, eval_episodes=1)
    assert (x.net_arch, x.batch_size, x.learning_rate, x.learning_starts, x.train_freq) == ((1024, 1024), 1024,
                                                                                           1e-4, 5000, 1)
    assert x.settings == "xirl"


def test_sb3_defaults_are_what_runs_had_before_the_engine():
    old = rl_config("sb3-defaults", total_steps=10, eval_every=10, eval_episodes=1)
    assert old.backend == "sb3" and old.ent_coef_init == 1.0 and old.ent_lr == 0.0 and old.initial_updates == 0
    assert (old.batch_size, old.learning_rate, old.tau, old.train_freq, old.net_arch) == (256, 3e-4, 0.005, 1,
                                                                                         (256, 256))


def test_unknown_backend_and_settings_list_the_valid_ones():
    with pytest.raises(UnknownNameError, match="unknown RL backend.*'jax'.*sb3, sbx"):
        RLConfig(total_steps=10, eval_every=10, eval_episodes=1, backend="jax")
    with pytest.raises(UnknownNameError, match="SAC settings 'sacv3'.*sacv2"):
        rl_config("sacv3", total_steps=10, eval_every=10, eval_episodes=1)
    with pytest.raises(ConfigError, match="adam_fused.*needs rl.backend = 'sb3'"):
        RLConfig(total_steps=10, eval_every=10, eval_episodes=1, adam_fused=True)


def test_protocol_files_choose_settings_and_backend_and_name_bad_ones(tmp_path):
    proto = load_protocol(write(tmp_path, TOY.replace("batch_size = 32", 'settings = "xirl"\nbatch_size = 32')))
    rl = proto.expand("smoke")[0].rl
    assert rl.settings == "xirl" and rl.learning_rate == 1e-4 and rl.batch_size == 32  # the table over the settings
    with pytest.raises(ConfigError, match=r"toy\.toml: field 'profiles\.smoke\.rl\.settings' is 'fast'.*sacv2"):
        load_protocol(write(tmp_path, TOY.replace("batch_size = 32", 'settings = "fast"\nbatch_size = 32')))
    with pytest.raises(ConfigError, match=r"toy\.toml: profiles\.smoke\.rl: unknown RL backend \(rl\.backend\) "
                                          r"'torch'; known: sb3, sbx"):
        load_protocol(write(tmp_path, TOY.replace("batch_size = 32", 'backend = "torch"\nbatch_size = 32')))
    with pytest.raises(ConfigError, match=r"field 'backends'.*'jx'"):
        load_protocol(write(tmp_path, TOY.replace('methods = ["env_reward"]', 'methods = ["env_reward"]\n'
                                                                              'backends = ["sbx", "jx"]')))


def test_a_protocol_can_run_both_backends_side_by_side(tmp_path):
    both = load_protocol(write(tmp_path, TOY.replace('methods = ["env_reward"]',
                                                     'methods = ["env_reward"]\nbackends = ["sbx", "sb3"]')))
    runs = both.expand("smoke")
    assert [r.rl.backend for r in runs] == ["sbx", "sb3"]
    assert len({r.run_id for r in runs}) == 2 and "(sb3)" in runs[1].label()
    assert both.fingerprint() != load_protocol(write(tmp_path, TOY)).fingerprint()


def test_stored_runs_keep_their_ids_and_read_as_the_old_engine(tmp_path):
    """A record from before the engine fields reads as sb3 with SB3's own temperature, under the same run id."""
    old_toy = TOY.replace("batch_size = 32", "batch_size = 32\nsettings = 'sb3-defaults'").replace(
        "initial_updates = 0\n", "")
    run = load_protocol(write(tmp_path, old_toy)).expand("smoke")[0]
    stored = run.to_json()
    for key in [*RL_FIELDS_ADDED, "settings"]:
        stored["rl"].pop(key)
    back = RunSpec.from_json(stored)
    assert back.rl.backend == "sb3" and back.rl.ent_coef_init == 1.0 and back.run_id == run.run_id
    # A committed record of the old engine keeps the id it was stored under.
    import json

    records = sorted(Path("reports/results/env-reward-reach/small/runs").glob("*.json"))
    assert records
    doc = json.loads(records[0].read_text())
    assert RunSpec.from_json(doc["spec"]).run_id == doc["run_id"]


def test_missing_sbx_says_what_to_install(monkeypatch):
    import irlbench.protocols.rl as rl_mod

    monkeypatch.setattr(rl_mod, "_SBX_SAC", None)
    monkeypatch.setitem(sys.modules, "sbx", None)  # import sbx raises ImportError
    with pytest.raises(ConfigError, match=re.escape("needs the sbx-rl package (JAX's SAC): pip install sbx-rl")):
        rl_mod.make_sac(RLConfig(total_steps=10, eval_every=10, eval_episodes=1), None, 0)


ONE_CORE = """
import hashlib, json, os, sys
import numpy as np
allowed = os.sched_getaffinity(0)
import irlbench.protocols.rl as R
if sys.argv[1] == "cores-at-start":  # what the engine did before: pools sized by every core the process sees
    R._start_jax_on_one_core = lambda: None
from irlbench.protocols.spec import RLConfig
from tests.protocols.test_rl import CountingModel, make_env
agents = []
rl = RLConfig(total_steps=300, eval_every=300, eval_episodes=1, learning_starts=100, initial_updates=20)
R.train_sac(make_env, CountingModel(), rl, seed=0, on_trained=agents.append)
import jax
params = jax.tree_util.tree_leaves((agents[0].policy.actor_state.params, agents[0].policy.qf_state.params))
names = [open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")]
restored = all(os.sched_getaffinity(int(t)) == allowed for t in os.listdir("/proc/self/task"))  # every thread
print(json.dumps({"eigen": names.count("tf_XLAEigen"), "restored": restored,
                  "async": jax.config.read("jax_cpu_enable_async_dispatch"), "flags": os.environ.get("XLA_FLAGS"),
                  "params": hashlib.sha256(b"".join(np.asarray(p).tobytes() for p in params)).hexdigest()}))
"""


def one_core_probe(mode: str, cores: set[int] | None = None) -> dict:
    import json
    import subprocess

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    def narrow() -> None:  # in the child, before it starts
        if cores:
            os.sched_setaffinity(0, cores)

    out = subprocess.run([sys.executable, "-c", ONE_CORE, mode], capture_output=True, text=True, check=True, env=env,
                         cwd=Path(__file__).parents[2], preexec_fn=narrow)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
                    reason="needs Linux and at least 2 cores")
def test_sbx_starts_jax_on_one_core_and_its_runs_do_not_depend_on_the_cores():
    """A worker uses one core: XLA's compute pool has one thread and dispatch is synchronous; the process's own
    affinity is left as it was. So a seeded run is the same on a machine of one core or many (XLA splits its
    products by the pool's size, which changes their rounding)."""
    many = one_core_probe("engine")
    assert many["eigen"] == 1 and many["restored"] and many["async"] is False
    assert "xla_cpu_multi_thread_eigen=false" in many["flags"]
    one = one_core_probe("engine", cores={min(os.sched_getaffinity(0))})
    assert one["params"] == many["params"]


def test_a_second_sbx_agent_compiles_nothing():
    """Agents of the same networks and optimizer share their jitted functions: a run after the first in a worker
    pays no JAX compilation; other widths still get their own."""
    import jax

    from irlbench.protocols.rl import train_sac

    compiles: list[float] = []
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, secs, **kw: compiles.append(secs) if event == "/jax/core/compile/backend_compile_duration"
        else None)
    rl = RLConfig(total_steps=90, eval_every=90, eval_episodes=1, learning_starts=40, batch_size=16,
                  net_arch=(12, 12), initial_updates=5)
    train_sac(make_env, CountingModel(), rl, seed=0)
    first = len(compiles)
    train_sac(make_env, CountingModel(), rl, seed=1)
    assert first > 0 and len(compiles) == first
    train_sac(make_env, CountingModel(), dataclasses.replace(rl, net_arch=(10, 10)), seed=0)
    assert len(compiles) > first


@pytest.mark.parametrize("backend", BACKENDS)
def test_both_backends_apply_the_reference_temperature_and_burst(backend):
    """alpha starts at 0.1 with its own Adam (lr 1e-4, beta1 0.5), and learning starts with a burst of updates."""
    from irlbench.protocols.rl import train_sac

    rl = RLConfig(total_steps=120, eval_every=120, eval_episodes=1, learning_starts=60, batch_size=16,
                  net_arch=(8, 8), initial_updates=25, backend=backend)
    agents = []
    curve, timings = train_sac(make_env, CountingModel(), rl, seed=0, on_trained=agents.append)
    agent = agents[0]
    # Train calls after each rollout of 2 steps once past 60 steps: at 62, 64, ..., 120 (30 calls); the first
    # makes the burst instead of its one update.
    assert agent._n_updates == 25 + 29
    assert curve[0]["step"] == 0 and curve[-1]["step"] == 120 and timings["env_steps_per_s"] > 0
    if backend == "sb3":
        group = agent.ent_coef_optimizer.param_groups[0]
        assert group["lr"] == 1e-4 and group["betas"] == (0.5, 0.999)  # kept through SB3's lr updates
        alpha = agent.log_ent_coef.exp().item()
    else:
        alpha = float(agent.ent_coef.apply({"params": agent.ent_coef_state.params}))
    # From 0.1, Adam moves log(alpha) by about its learning rate per update: 54 updates at 1e-4 stay within
    # 0.0081 of log(0.1); at the actor's 1e-3 (SB3's and SBX's own choice) they would not.
    assert 0 < abs(np.log(alpha / 0.1)) < 54 * 1e-4 * 1.5


def test_sbx_exploration_keeps_sbx_s_own_actions():
    """The fused split-and-sample call gives the actions SBX's two calls give, from the same keys."""
    from sbx.sac.policies import SACPolicy

    from irlbench.protocols.rl import make_sac

    rl = RLConfig(total_steps=10, eval_every=10, eval_episodes=1, net_arch=(8, 8))
    from stable_baselines3.common.vec_env import DummyVecEnv

    agent = make_sac(rl, DummyVecEnv([make_env]), seed=3)
    policy = agent.policy
    assert type(policy).__mro__[1] is SACPolicy
    obs = np.zeros((1, *agent.observation_space.shape), np.float32)
    key = policy.key
    ours = [np.asarray(policy._predict(obs)) for _ in range(3)]
    policy.key = key
    theirs = [np.asarray(SACPolicy._predict(policy, obs)) for _ in range(3)]
    np.testing.assert_array_equal(np.stack(ours), np.stack(theirs))


def test_every_builtin_settings_entry_builds():
    for name in SAC_SETTINGS:
        assert rl_config(name, total_steps=10, eval_every=10, eval_episodes=1).settings == name


def test_results_of_another_engine_are_refused_unless_asked_for(tmp_path):
    from irlbench.protocols.runner import ProtocolMismatchError, SerialExecutor, run_protocol

    sb3 = load_protocol(write(tmp_path, TOY.replace("batch_size = 32", 'backend = "sb3"\nbatch_size = 32')))
    summary = run_protocol(sb3, "smoke", tmp_path / "out", SerialExecutor(), measure=())
    assert summary.finished == 1
    sbx = load_protocol(write(tmp_path, TOY))  # same name and version, another engine
    with pytest.raises(ProtocolMismatchError, match=r"holds runs of another RL engine \(1 of engine 'sb3'\); this "
                                                    r"protocol runs sbx\..*--allow-mixed"):
        run_protocol(sbx, "smoke", tmp_path / "out", SerialExecutor(), measure=(), rl=False)
    run_protocol(sbx, "smoke", tmp_path / "out", SerialExecutor(), measure=(), rl=False, allow_mixed=True)


def _fingerprint(agent) -> str:
    """A hash of the actor's parameters, whichever backend trains it."""
    import hashlib

    if hasattr(agent.policy, "actor_state"):
        import jax

        leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves(agent.policy.actor_state.params)]
    else:
        leaves = [p.detach().numpy() for p in agent.policy.actor.parameters()]
    return hashlib.sha1(b"".join(x.tobytes() for x in leaves)).hexdigest()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_runs_agent_at_a_step_does_not_depend_on_its_length_its_evaluations_or_earlier_runs(backend, monkeypatch):
    """A shorter run is the start of a longer one: at every step both evaluate, the actor is bit for bit the
    same, whatever the run's total steps (its replay buffer is sized min(buffer_size, total_steps)), how often
    it is evaluated, or which agents this process trained before. So one run's curve at step k is another's."""
    from irlbench.protocols import rl as rlmod

    seen: list[tuple[int, str]] = []
    evaluate = rlmod.EvalCurveCallback._evaluate

    def fingerprinting(self):
        seen.append((int(self.num_timesteps), _fingerprint(self.model)))
        evaluate(self)

    monkeypatch.setattr(rlmod.EvalCurveCallback, "_evaluate", fingerprinting)
    base = RLConfig(total_steps=160, eval_every=40, eval_episodes=1, learning_starts=40, batch_size=16,
                    net_arch=(8, 8), initial_updates=10, buffer_size=120, backend=backend)

    def run(seed: int = 0, **changes) -> dict[int, str]:
        seen.clear()
        rlmod.train_sac(make_env, CountingModel(), dataclasses.replace(base, **changes), seed=seed)
        return dict(seen)

    short = run(total_steps=80)                 # its buffer holds 80, the long run's 120 (full at 120)
    run(seed=1)                                 # another agent in between, same networks
    sparse = run(eval_every=80)
    full = run()
    assert sorted(short) == [0, 40, 80] and sorted(sparse) == [0, 80, 160] and sorted(full) == [0, 40, 80, 120, 160]
    # nothing trains before learning_starts (40, evaluated before its first update); then every evaluation
    # sees a changed actor
    assert full[0] == full[40] and len({full[k] for k in (40, 80, 120, 160)}) == 4
    assert all(full[k] == v for k, v in short.items()) and all(full[k] == v for k, v in sparse.items())
