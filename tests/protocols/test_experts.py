"""SAC experts trained here are loaded by the X-MAGICAL task as demonstrator 'sac'."""

from __future__ import annotations

import json

import numpy as np
import pytest

from irlbench.protocols.experts import train_sac_expert
from irlbench.protocols.spec import RLConfig
from irlbench.tasks import get_task

pytest.importorskip("pymunk")


def test_trained_expert_round_trips_into_demos(tmp_path, monkeypatch):
    rl = RLConfig(total_steps=300, eval_every=300, eval_episodes=1, learning_starts=100, batch_size=32,
                  net_arch=(16, 16))
    pt = train_sac_expert("xmagical/sweep-to-top:longstick", 0, rl, tmp_path)
    meta = json.loads(pt.with_suffix(".json").read_text())
    assert pt.parent.name == "longstick-standard" and meta["net_arch"] == [16, 16] and meta["act_dim"] == 2
    monkeypatch.setenv("IRLBENCH_XMAGICAL_EXPERTS", str(tmp_path))
    task = get_task("xmagical/sweep-to-top")
    spec = task.resolve("xmagical/sweep-to-top:longstick")
    a = task.record_demo(spec, "sac", seed=3)
    b = task.record_demo(spec, "sac", seed=3)
    assert a.demonstrator == "sac" and len(a) > 1
    np.testing.assert_array_equal(a.actions, b.actions)  # deterministic actor


def test_saved_actor_acts_like_the_sac_agent(tmp_path):
    from stable_baselines3 import SAC

    from irlbench.protocols.experts import save_actor
    from irlbench.tasks.xmagical.experts import SACExpert

    task = get_task("xmagical/sweep-to-top")
    env = task.make_env(task.resolve("xmagical/sweep-to-top:gripper"))
    agent = SAC("MlpPolicy", env, policy_kwargs={"net_arch": [32, 24]}, seed=0, device="cpu")
    pt = save_actor(agent, tmp_path / "policy_0.pt", {"seed": 0})
    expert = SACExpert(pt, json.loads(pt.with_suffix(".json").read_text()))
    expert.reset(env.unwrapped)
    rng = np.random.default_rng(0)
    for _ in range(5):
        obs = rng.normal(size=env.observation_space.shape).astype(np.float32)
        want, _ = agent.predict(obs, deterministic=True)
        np.testing.assert_allclose(expert.act(obs), want, atol=1e-5)
