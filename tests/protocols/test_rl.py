"""The learned-reward vec-env wrapper and evaluation."""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from irlbench.methods.base import ObsBatch, RewardModel
from irlbench.protocols.rl import LearnedRewardVecEnv, evaluate
from tests.toy_task import ToyExpert, ToyReachTask


class CountingModel(RewardModel):
    """Reward = −(effector x of the state); records each call's batch."""

    method = "counting"

    def __init__(self):
        super().__init__(None)
        self.calls: list[ObsBatch] = []

    def rewards(self, batch: ObsBatch) -> np.ndarray:
        self.calls.append(batch)
        return -batch.states[:, 0].astype(np.float32)


def make_env():
    return ToyReachTask().make_env(None)


def test_one_model_call_per_step_for_all_envs_and_terminal_obs_used():
    model = CountingModel()
    venv = LearnedRewardVecEnv(DummyVecEnv([make_env] * 3), model)
    venv.seed(0)
    venv.reset()
    for t in range(ToyReachTask.episode_steps):
        obs, rew, done, infos = venv.step(np.ones((3, 2), np.float32))
        assert len(model.calls) == t + 1
        batch = model.calls[-1]
        assert batch.boxes.shape == (3, 2, 4) and batch.states.shape == (3, 5)
        for i in range(3):
            assert infos[i]["learned_reward"] == rew[i]
            assert rew[i] != infos[i]["env_reward"]  # replaced, and the env's own reward is kept
    # The last step ended every episode: the reward must come from the terminal state, not the reset one.
    assert done.all()
    terminal = np.stack([info["terminal_observation"] for info in infos])
    np.testing.assert_allclose(rew, -terminal[:, 0])
    assert not np.allclose(rew, -obs[:, 0])


class ExpertAgent:
    def __init__(self, speed):
        self.expert = ToyExpert(speed)

    def predict(self, obs, deterministic=True):
        return self.expert.act(obs), None


def test_evaluate_latches_success_and_is_seeded():
    good = evaluate(ExpertAgent(1.0), make_env, CountingModel(), episodes=4, seed=42)
    idle = evaluate(ExpertAgent(0.0), make_env, CountingModel(), episodes=4, seed=42)
    assert good["success"] == 1.0 and good["score"] == 1.0
    assert idle["success"] == 0.0 and idle["env_return"] < good["env_return"]
    a, b = (evaluate(ExpertAgent(0.5), make_env, CountingModel(), 3, seed=7) for _ in range(2))
    assert a == b
    assert np.isfinite(good["learned_return"])


def test_evaluate_keeps_the_secondary_measures_a_task_logs():
    import gymnasium as gym

    class Within15(gym.Wrapper):  # a task that also logs a 15 cm indicator, as Push and the state Pusher do
        def step(self, action):
            obs, r, term, trunc, info = self.env.step(action)
            return obs, r, term, trunc, {**info, "success_15": info["distance"] < 0.15}

    good = evaluate(ExpertAgent(1.0), make_env, None, episodes=3, seed=42)
    idle = evaluate(ExpertAgent(0.0), make_env, None, episodes=3, seed=42)
    assert good["final_distance"] < 0.05 < 0.3 < idle["final_distance"]
    assert "success_15" not in good and "success_05" not in good  # only what the task's info has
    slow = evaluate(ExpertAgent(0.02), lambda: Within15(make_env()), None, episodes=3, seed=42)
    fast = evaluate(ExpertAgent(1.0), lambda: Within15(make_env()), None, episodes=3, seed=42)
    assert slow["success_15"] == 0.0 and fast["success_15"] == 1.0


def test_zero_action_reference_never_moves_and_uses_the_runs_evaluation_episodes():
    from irlbench.protocols.rl import ZeroActionPolicy, zero_action_evaluation
    from irlbench.protocols.spec import RLConfig

    rl = RLConfig(total_steps=10, eval_every=10, eval_episodes=3, learning_starts=1)
    ref = zero_action_evaluation(make_env, rl, seed=0)
    assert ref["success"] == 0.0 and ref["learned_return"] != ref["learned_return"]  # no model: nan
    env = make_env()
    obs, _ = env.reset(seed=0 + rl.eval_seed_offset)
    start = float(obs[4])  # the toy's observation ends with the distance to the goal
    first = evaluate(ZeroActionPolicy(env.action_space), make_env, None, 1, seed=rl.eval_seed_offset)
    assert abs(first["final_distance"] - start) < 1e-6  # it never moved
    assert zero_action_evaluation(make_env, rl, seed=1) != ref  # another seed: other episodes


def test_adam_fused_reaches_sacs_actor_and_critic_optimizers():
    from irlbench.protocols.rl import train_sac
    from irlbench.protocols.spec import RLConfig

    seen = {}
    for fused in (False, True):
        rl = RLConfig(total_steps=120, eval_every=120, eval_episodes=1, learning_starts=60, batch_size=16,
                      net_arch=(8, 8), adam_fused=fused, backend="sb3")

        def keep(agent, fused=fused):
            seen[fused] = [bool(opt.defaults.get("fused")) for opt in
                           (agent.policy.actor.optimizer, agent.policy.critic.optimizer)]

        train_sac(make_env, CountingModel(), rl, seed=0, on_trained=keep)
    assert seen == {False: [False, False], True: [True, True]}
