"""RL on a learned reward: SAC (``sbx``: stable-baselines3's JAX SAC, or ``sb3``: its torch SAC), a batched
reward wrapper, and evaluation.

Both backends run the same hyperparameters (``RLConfig``: the reference's sacv2 settings by default), through
stable-baselines3's one training loop, replay buffer and callbacks, so a run's record, curve and evaluation do
not depend on the backend. Two things stable-baselines3 and SBX do not offer are added here for both: the
temperature's own Adam (learning rate and beta1, sacv2's ``--alpha_lr``/``--alpha_beta``) and the burst of
``initial_updates`` updates when learning starts (sacv2's ``train.py``). Both learn log(alpha) (the reference
steps alpha itself), a named deviation.

The policy observes the task's state; the reward model sees what it consumes (boxes, frames,
state), which the task env puts into ``info`` at step time. Evaluation follows the reference:
deterministic actions, env seed = run seed + 42, success latched over the episode, read from
``info`` at the episode's last step.

Evaluation also keeps secondary measures where a task's ``info`` has them (``SECONDARY``): the
distance to the goal and the 5 / 15 cm indicators at each episode's last step (not latched). They
are not the paper's metric; they tell methods apart at budgets that leave every success at zero.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from irlbench.methods.base import ObsBatch, RewardModel
from irlbench.protocols.spec import RLConfig
from irlbench.tasks.errors import ConfigError

SECONDARY = {"distance": "final_distance", "success_05": "success_05", "success_15": "success_15"}
"""``info`` key at an episode's last step -> name of its mean in an evaluation's results."""


def _stack(infos: list[dict], key: str) -> np.ndarray | None:
    if key not in infos[0]:
        return None
    return np.stack([info[key] for info in infos])


class LearnedRewardVecEnv(VecEnvWrapper):
    """Replaces the env reward with a learned one, scoring all envs in one model call per step.

    The env's own reward stays in ``info['env_reward']``; the learned one is also written to
    ``info['learned_reward']``.
    """

    def __init__(self, venv: VecEnv, model: RewardModel):
        super().__init__(venv)
        self.model = model

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):  # type: ignore[override]
        obs, env_rewards, dones, infos = self.venv.step_wait()
        states = np.array(obs, copy=True)
        for i, done in enumerate(dones):
            # CRUCIAL: an auto-reset env already returns the *next* episode's first observation;
            # the reward belongs to the terminal one (boxes/frames in info are pre-reset too).
            if done and "terminal_observation" in infos[i]:
                states[i] = infos[i]["terminal_observation"]
        batch = ObsBatch(frames=_stack(infos, "frames"), boxes=_stack(infos, "boxes"), states=states,
                         env_rewards=np.asarray(env_rewards, dtype=np.float32))
        rewards = self.model.rewards(batch).astype(np.float32)
        if rewards.shape != (self.num_envs,):
            raise RuntimeError(f"{self.model.method} returned rewards of shape {rewards.shape}, "
                               f"expected ({self.num_envs},)")
        for info, r in zip(infos, rewards):
            info["learned_reward"] = float(r)
        return obs, rewards, dones, infos


def evaluate(policy: Any, make_env: Callable[[], Any], model: RewardModel | None, episodes: int,
             seed: int) -> dict[str, float]:
    """Mean success, score, env return and learned return over ``episodes`` deterministic episodes.

    The env is reset with ``seed`` once, so every evaluation sees the same sequence of starts.
    """
    env = make_env()
    success, score, env_ret, steps_per_ep = [], [], [], []
    secondary: dict[str, list[float]] = {}
    frames, boxes, states, rews = [], [], [], []
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(episodes):
            done, ret, n = False, 0.0, 0
            info: dict = {}
            while not done:
                action, _ = policy.predict(obs, deterministic=True)
                obs, r, terminated, truncated, info = env.step(action)
                done = terminated or truncated
                ret += float(r)
                n += 1
                boxes.append(info["boxes"])
                states.append(obs)
                rews.append(r)
                if "frames" in info:
                    frames.append(info["frames"])
            success.append(float(info["success"]))
            for key, name in SECONDARY.items():
                if key in info:
                    secondary.setdefault(name, []).append(float(info[key]))
            score.append(float(info["score"]))
            env_ret.append(ret)
            steps_per_ep.append(n)
            obs, _ = env.reset()
    finally:
        env.close()
    learned = float("nan")
    if model is not None:
        batch = ObsBatch(frames=np.stack(frames) if frames else None, boxes=np.stack(boxes),
                         states=np.stack(states).astype(np.float32), env_rewards=np.asarray(rews, np.float32))
        r = model.rewards(batch)
        learned = float(np.mean([seg.sum() for seg in np.split(r, np.cumsum(steps_per_ep)[:-1])]))
    return {"success": float(np.mean(success)), "score": float(np.mean(score)),
            "env_return": float(np.mean(env_ret)), "learned_return": learned,
            **{name: float(np.mean(v)) for name, v in secondary.items() if len(v) == episodes}}


class ZeroActionPolicy:
    """Always the zero action (clipped into the action space): the arm or agent never moves on its own.

    Evaluated on a run's own evaluation episodes it gives the chance level of that run's numbers: what a
    task scores when the object starts at the goal, or drifts there, without any policy.
    """

    def __init__(self, action_space: Any):
        self.action = np.clip(np.zeros(action_space.shape, action_space.dtype), action_space.low, action_space.high)

    def predict(self, obs: Any, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return self.action, None


def zero_action_evaluation(make_env: Callable[[], Any], rl: RLConfig, seed: int) -> dict[str, float]:
    """``evaluate`` of ``ZeroActionPolicy`` on the episodes a run of ``seed`` is evaluated on."""
    env = make_env()
    policy = ZeroActionPolicy(env.action_space)
    env.close()
    return evaluate(policy, make_env, None, rl.eval_episodes, seed + rl.eval_seed_offset)


class EvalCurveCallback(BaseCallback):
    """Evaluates every ``eval_every`` env steps (and before training) and keeps the curve."""

    def __init__(self, eval_fn: Callable[[], dict[str, float]], eval_every: int,
                 on_eval: Callable[[dict], None] | None = None):
        super().__init__()
        self.eval_fn, self.eval_every, self.on_eval = eval_fn, eval_every, on_eval
        self.curve: list[dict] = []
        self._next = 0

    def _evaluate(self) -> None:
        row = {"step": int(self.num_timesteps), **self.eval_fn()}
        self.curve.append(row)
        for k, v in row.items():
            if k != "step":
                self.logger.record(f"eval/{k}", v)
        if self.on_eval:
            self.on_eval(row)
        self._next = self.num_timesteps + self.eval_every

    def _on_training_start(self) -> None:
        self._evaluate()

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next:
            self._evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.curve or self.curve[-1]["step"] < self.num_timesteps:
            self._evaluate()


ONE_THREAD_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
"""XLA's flags for one compute thread on the CPU (a Ray task has one core; torch gets ``set_num_threads(1)``)."""


def _start_jax_on_one_core() -> None:
    """Start JAX's CPU client so that a worker uses one core, as a Ray task of one CPU is given.

    XLA's flags only count before JAX starts; its CPU client sizes its thread pools from the cores the process
    may run on at that moment, so it starts with the process's affinity narrowed to one core (restored at once on
    every thread: the process is not pinned). Dispatch is synchronous, so each update runs on the calling thread: with
    asynchronous dispatch the env loop and the update ran on two threads that hand the parameters back and
    forth, which cost 20-30 % of the env steps/s and took 1.25 cores (measured on xArm Reach, 2 cores).
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_multi_thread_eigen" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {ONE_THREAD_XLA}".strip()
    allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    if allowed and len(allowed) > 1:
        os.sched_setaffinity(0, {min(allowed)})
    try:
        import jax

        jax.config.update("jax_cpu_enable_async_dispatch", False)
        jax.devices("cpu")  # starts the client (and its pools) now
    finally:
        if allowed and len(allowed) > 1:
            # Threads inherit their creator's affinity: set it back on every thread of the process, JAX's included
            # (left pinned, every worker's JAX threads, its compiler's among them, would share one core).
            for tid in os.listdir("/proc/self/task") if os.path.isdir("/proc/self/task") else ["0"]:
                try:
                    os.sched_setaffinity(int(tid), allowed)
                except OSError:  # a thread that ended meanwhile
                    pass


def _sbx_sac() -> type:
    """SBX's SAC class, with JAX started on one core (``_start_jax_on_one_core``)."""
    global _SBX_SAC
    if _SBX_SAC is not None:
        return _SBX_SAC
    try:
        _start_jax_on_one_core()  # before sbx's imports can start JAX
        import sbx  # noqa: F401
    except ImportError as e:
        raise ConfigError(f"rl.backend = 'sbx' needs the sbx-rl package (JAX's SAC): pip install sbx-rl, or set "
                          f"rl.backend = 'sb3' in the protocol's [profiles.<profile>.rl] table ({e})") from None
    _SBX_SAC = _sbx_reference_sac()
    return _SBX_SAC


_SBX_SAC: type | None = None


def _temperature_lr(agent: Any, rl: RLConfig) -> float:
    return rl.ent_lr or float(agent.lr_schedule(1))


class _SB3SAC(SAC):
    """stable-baselines3's SAC with the temperature's own Adam and the initial burst of updates."""

    def __init__(self, *args: Any, rl: RLConfig, **kwargs: Any):
        self._rl, self._burst = rl, rl.initial_updates
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.ent_coef_optimizer is not None and (self._rl.ent_lr or self._rl.ent_beta1 != 0.9):
            import torch

            self.ent_coef_optimizer = torch.optim.Adam([self.log_ent_coef], lr=_temperature_lr(self, self._rl),
                                                       betas=(self._rl.ent_beta1, 0.999))

    def _update_learning_rate(self, optimizers: Any) -> None:
        if self._rl.ent_lr:  # the temperature keeps its own rate (SB3 would set the actor's)
            optimizers = [o for o in optimizers if o is not self.ent_coef_optimizer]
        super()._update_learning_rate(optimizers)

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        if self._burst:
            gradient_steps, self._burst = self._burst, 0
        super().train(gradient_steps=gradient_steps, batch_size=batch_size)


def _sbx_reference_sac() -> type:
    import jax
    import optax
    import sbx
    from flax.training.train_state import TrainState
    from sbx.sac.policies import SACPolicy
    from sbx.sac.sac import EntropyCoef

    @jax.jit
    def sample(actor_state: Any, obs: Any, key: Any) -> tuple[Any, Any, Any]:
        key, noise_key = jax.random.split(key, 2)
        return actor_state.apply_fn(actor_state.params, obs).sample(seed=noise_key), key, noise_key

    class _Policy(SACPolicy):
        """SBX's SAC policy, with the exploration step's key split and sample in one jitted call (SBX makes
        two dispatches): the same actions from the same keys, about 20% more env steps/s on xArm Reach. Its
        train states share their functions with every earlier agent of the same networks (``_shared``)."""

        def build(self, key: Any, lr_schedule: Any, qf_learning_rate: float) -> Any:
            key = super().build(key, lr_schedule, qf_learning_rate)
            tx_key = (self.optimizer_class, repr(sorted(self.optimizer_kwargs.items())))
            self.actor_state = _shared(self.actor_state, ("actor", lr_schedule(1), *tx_key))
            self.qf_state = _shared(self.qf_state, ("qf", qf_learning_rate, *tx_key))
            return key

        def _predict(self, observation: Any, deterministic: bool = False) -> Any:
            if deterministic or self.use_sde:
                return super()._predict(observation, deterministic=deterministic)
            # The keys are plain attributes: set them past torch's Module.__setattr__ (SB3 policies are torch
            # modules), which costs more than the jitted call's dispatch.
            action, self.__dict__["key"], self.__dict__["noise_key"] = sample(self.actor_state, observation,
                                                                              self.key)
            return action

    class _SBXSAC(sbx.SAC):
        """SBX's SAC with the temperature's own Adam and the initial burst of updates."""

        policy_aliases = {**sbx.SAC.policy_aliases, "MlpPolicy": _Policy}

        def __init__(self, *args: Any, rl: RLConfig, **kwargs: Any):
            self._rl, self._burst = rl, rl.initial_updates
            super().__init__(*args, **kwargs)

        def _setup_model(self) -> None:
            super()._setup_model()
            if isinstance(self.ent_coef, EntropyCoef) and (self._rl.ent_lr or self._rl.ent_beta1 != 0.9):
                self.ent_coef_state = TrainState.create(
                    apply_fn=self.ent_coef.apply, params=self.ent_coef_state.params,
                    tx=optax.adam(learning_rate=_temperature_lr(self, self._rl), b1=self._rl.ent_beta1))
                self.ent_coef_state = _shared(self.ent_coef_state, ("temperature", _temperature_lr(self, self._rl),
                                                                    self._rl.ent_beta1))
            else:
                self.ent_coef_state = _shared(self.ent_coef_state, ("temperature", float(self.lr_schedule(1)), 0.9))

        def train(self, gradient_steps: int, batch_size: int) -> None:
            """SBX's ``train`` without what costs more than the math on a small MLP: the batch goes from the
            replay buffer's arrays to the jitted update as numpy (SBX goes through torch tensors), and nothing
            waits for the losses (SBX logs four, each a sync). The rates are constant (``RLConfig``), so the
            per-call learning-rate update SBX makes is a no-op, and its parameter resets are off."""
            if self._burst:
                gradient_steps, self._burst = self._burst, 0
            data = _replay_sample(self.replay_buffer, batch_size * gradient_steps, self.gamma)
            (self.policy.qf_state, self.policy.actor_state, self.ent_coef_state, self.key, _) = self._train(
                self.tau, self.target_entropy, gradient_steps, data, self.policy_delay,
                (self._n_updates + 1) % self.policy_delay, self.policy.qf_state, self.policy.actor_state,
                self.ent_coef_state, self.key)
            self._n_updates += gradient_steps

    return _SBXSAC


_SHARED_FNS: dict[tuple, tuple[Any, Any]] = {}


def _shared(state: Any, tx_key: tuple) -> Any:
    """``state`` with the network function and optimizer of the first agent built with the same network and
    optimizer settings in this process.

    A flax train state carries both as static fields, so JAX's compilation caches key on them: each new agent's
    own bound method and optax closures made SBX trace and compile every jitted function again (1 to 5 s per
    run, most of a short one). The shared ones compute the same thing: the network module's fields and the
    optimizer's construction arguments are the key.
    """
    module = state.apply_fn.__self__
    fields = tuple((f.name, repr(getattr(module, f.name))) for f in dataclasses.fields(module)
                   if f.name not in ("parent", "name"))
    apply_fn, tx = _SHARED_FNS.setdefault((type(module), fields, repr(tx_key)), (state.apply_fn, state.tx))
    return state.replace(apply_fn=apply_fn, tx=tx)


def _replay_sample(buffer: Any, n: int, gamma: float) -> Any:
    """``n`` transitions drawn exactly as stable-baselines3's ``ReplayBuffer.sample`` draws them (the same two
    ``np.random`` draws, no observation normalisation: SBX's SAC has none here), as SBX's numpy batch."""
    from sbx.common.type_aliases import ReplayBufferSamplesNp

    assert not buffer.optimize_memory_usage, "a buffer of one array for obs and next obs samples differently"
    idx = np.random.randint(0, buffer.buffer_size if buffer.full else buffer.pos, size=n)
    env = np.random.randint(0, high=buffer.n_envs, size=(n,))
    return ReplayBufferSamplesNp(
        buffer.observations[idx, env, :], buffer.actions[idx, env, :], buffer.next_observations[idx, env, :],
        buffer.dones[idx, env] * (1 - buffer.timeouts[idx, env]), buffer.rewards[idx, env],
        np.full((n,), gamma, dtype=np.float32))


def make_sac(rl: RLConfig, env: VecEnv, seed: int, device: str = "cpu") -> Any:
    """The SAC agent of ``rl.backend`` with ``rl``'s hyperparameters on ``env`` (not trained yet), its networks on
    ``device`` (SBX: wherever JAX runs, its GPU when it has one and the worker was not kept to the CPU)."""
    kwargs: dict[str, Any] = {
        "learning_rate": rl.learning_rate, "buffer_size": min(rl.buffer_size, rl.total_steps),
        "learning_starts": rl.learning_starts, "batch_size": rl.batch_size, "tau": rl.tau, "gamma": rl.gamma,
        "train_freq": rl.train_freq, "gradient_steps": rl.gradient_steps,
        "ent_coef": "auto" if rl.ent_coef_init == 1.0 else f"auto_{rl.ent_coef_init}", "seed": seed, "verbose": 0}
    if rl.backend == "sb3":
        policy_kwargs = {"net_arch": list(rl.net_arch), "optimizer_kwargs": {"fused": True} if rl.adam_fused else {}}
        return _SB3SAC("MlpPolicy", env, rl=rl, policy_kwargs=policy_kwargs, device=device, **kwargs)
    return _sbx_sac()("MlpPolicy", env, rl=rl, policy_kwargs={"net_arch": list(rl.net_arch)}, **kwargs)


class StepReporter(BaseCallback):
    """Calls ``on_steps(env_steps_done, total_steps)`` at the start, at most every ``every_s`` seconds, and at
    the end: how a running run tells the driver how far it is."""

    def __init__(self, on_steps: Callable[[int, int], None], total: int, every_s: float = 2.0):
        super().__init__()
        self.on_steps, self.total, self.every_s = on_steps, total, every_s
        self._last = 0.0

    def _report(self) -> None:
        self._last = time.monotonic()
        self.on_steps(int(self.num_timesteps), self.total)

    def _on_training_start(self) -> None:
        self._report()

    def _on_step(self) -> bool:
        if time.monotonic() - self._last >= self.every_s:
            self._report()
        return True

    def _on_training_end(self) -> None:
        self._report()


def train_sac(make_env: Callable[[], Any], model: RewardModel, rl: RLConfig, seed: int,
              on_eval: Callable[[dict], None] | None = None,
              on_trained: Callable[[Any], None] | None = None,
              on_steps: Callable[[int, int], None] | None = None,
              device: str = "cpu") -> tuple[list[dict], dict[str, float]]:
    """Train SAC on ``model``'s reward; returns the evaluation curve and timings.

    ``on_trained`` receives the trained agent (e.g. to save its actor as an expert); ``on_steps(done, total)``
    hears about the env steps done every couple of seconds (``StepReporter``). ``device``: where the agent's
    networks train (``sb3``: torch's device; ``sbx``: JAX's platform, set before JAX starts by
    ``irlbench.protocols.device.prepare_jax``).
    """
    t0 = time.perf_counter()
    venv = DummyVecEnv([make_env for _ in range(rl.n_envs)])
    venv.seed(seed)
    env = LearnedRewardVecEnv(venv, model)
    agent = make_sac(rl, env, seed, device=device)
    eval_time = [0.0]

    def eval_fn() -> dict[str, float]:
        t = time.perf_counter()
        out = evaluate(agent, make_env, model, rl.eval_episodes, seed + rl.eval_seed_offset)
        eval_time[0] += time.perf_counter() - t
        return out

    callback = EvalCurveCallback(eval_fn, rl.eval_every, on_eval)
    callbacks = [callback, StepReporter(on_steps, rl.total_steps)] if on_steps else [callback]
    agent.learn(total_timesteps=rl.total_steps, callback=CallbackList(callbacks))
    env.close()
    if on_trained:
        on_trained(agent)
    total = time.perf_counter() - t0
    return callback.curve, {"rl_s": total - eval_time[0], "eval_s": eval_time[0],
                            "env_steps_per_s": rl.total_steps / max(total - eval_time[0], 1e-9)}
