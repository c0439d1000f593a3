"""Demonstrators for SweepToTop: the scripted expert, and SAC experts loaded from plain weight files.

Scripted (``scripted``): :class:`~irlbench.tasks.xmagical.controller.Sweeper` reading the env's scene. For demos,
:func:`sample_params` draws a style per episode from the demo seed (speed, margins, aim offset, job order,
action noise; for the gripper also the clearance its planned paths keep, its grip and how steeply it likes to
take blocks), so that 1000 demos differ the way rollouts of the paper's five SAC experts do (appendix C.1)
rather than repeating one trajectory per layout.

SAC (``sac``; appendix C.1: SAC trained on the env reward, five seeds per embodiment). Training lives in
``protocols/``; here only loading and acting. Layout under ``$IRLBENCH_XMAGICAL_EXPERTS``::

    <root>/<embodiment>-<variant>/policy_<k>.json   # architecture and provenance (k = 0, 1, ...)
    <root>/<embodiment>-<variant>/policy_<k>.pt     # torch state_dict of the actor, torch.save'd

The state_dict uses stable-baselines3's SAC actor names (``policy.actor.state_dict()``):
``latent_pi.{0,2,...}.weight/bias`` (Linear layers of the MLP, ReLU between), ``mu.weight/bias`` and
``log_std.weight/bias``. The JSON holds ``{"format": "irlbench-sac-actor-1", "obs_dim": S, "act_dim": A,
"net_arch": [256, 256], "frame_stack": 1}`` plus anything informative (``seed``, ``env_steps``,
``final_score``). The action is ``tanh(mu(latent_pi(obs)))`` (deterministic); with ``frame_stack`` k > 1
the input is the last k observations, oldest first, the first one repeated at reset (gymnasium's
``FrameStackObservation(padding_type="reset")``, flattened). Episode ``seed`` uses policy ``seed % n``.
Weights are read with ``torch.load(weights_only=True)``: never unpickled.
"""

from __future__ import annotations

import json
import os
from collections import deque
from pathlib import Path

import numpy as np

from irlbench.tasks.errors import ConfigError, CorruptFileError
from irlbench.tasks.xmagical.controller import Sweeper, SweepParams

EXPERTS_ENV = "IRLBENCH_XMAGICAL_EXPERTS"
SAC_FORMAT = "irlbench-sac-actor-1"  # the "format" tag of a saved actor's JSON; protocols.experts writes it
SAC_ACTOR_MODULES = ("latent_pi", "mu", "log_std")  # the SB3 actor's sub-modules a saved state_dict holds


def sample_params(embodiment: str, seed: int) -> SweepParams:
    """A per-episode style for the scripted expert, drawn from ``seed``.

    The ranges are narrow where the horizon is tight (the short stick needs nearly every step of its 100) and
    wider for the medium and long stick and for the gripper, whose planner leaves it about a quarter of its
    steps; all keep the mean final score >= 0.9.
    """
    rng = np.random.default_rng([seed, 7919])
    u = lambda lo, hi: float(rng.uniform(lo, hi))  # noqa: E731
    if embodiment == "gripper":
        # speeds, margins, the gap its paths keep, how hard it grips, how much it minds taking a block at a
        # slant (which changes the approach angles it picks), its order and noise
        return SweepParams(
            speed=u(0.65, 0.8), push_speed=u(0.6, 0.8), margin=u(0.01, 0.05), standoff=u(0.0, 0.08),
            clearance=u(0.03, 0.07), cradle=u(0.2, 0.3), slant_cost=u(0.0, 0.02), turn_gain=u(0.8, 1.0),
            noise=u(0.0, 0.05), order=str(rng.choice(["best"] * 3 + ["nearest"] * 2 + ["left", "right"])),
            seed=int(rng.integers(2**31)))
    if embodiment == "shortstick":
        return SweepParams(
            speed=u(0.77, 0.8), push_speed=u(0.74, 0.8), margin=u(0.01, 0.04), standoff=u(0.01, 0.04),
            lane_clearance=u(0.0, 0.03), aim_offset=u(-0.05, 0.05), turn_gain=u(0.85, 1.0), noise=u(0.0, 0.02),
            order=str(rng.choice(["best", "best", "nearest"])), drift=u(0.2, 0.3), seed=int(rng.integers(2**31)))
    wide = embodiment == "mediumstick"
    return SweepParams(
        speed=u(0.65, 0.8), push_speed=u(0.6, 0.8), margin=u(0.01, 0.06), standoff=u(0.01, 0.08),
        lane_clearance=u(0.0, 0.05), aim_offset=u(-0.15, 0.15) if wide else u(-0.05, 0.05),
        turn_gain=u(0.8, 1.0), noise=u(0.0, 0.08),
        order=str(rng.choice(["best", "nearest", "left", "right"])), drift=u(0.2, 0.3),
        seed=int(rng.integers(2**31)))


class ScriptedExpert:
    """The scripted expert as a :class:`irlbench.tasks.base.Policy` (it reads the env's scene, not just ``obs``)."""

    def __init__(self, embodiment: str, params: SweepParams | None = None):
        self.embodiment = embodiment
        self.params = params or SweepParams()
        self.sweeper = Sweeper(embodiment, self.params)
        self.env = None

    def reset(self, env) -> None:
        self.env = env.unwrapped
        self.sweeper.reset()

    def act(self, obs: np.ndarray) -> np.ndarray:
        if self.env is None:
            raise ConfigError("ScriptedExpert.act called before reset(env)")
        return self.sweeper.act(self.env.scene())


class SACExpert:
    """A trained SAC actor, loaded from ``policy_<k>.pt`` + ``.json`` (see the module docstring)."""

    def __init__(self, weights: Path, meta: dict):
        import torch
        from torch import nn

        for key in ("obs_dim", "act_dim", "net_arch"):
            if key not in meta:
                raise CorruptFileError(f"{weights.with_suffix('.json')} lacks {key!r}; see tasks/xmagical/experts.py")
        if meta.get("format", SAC_FORMAT) != SAC_FORMAT:
            raise CorruptFileError(f"{weights.with_suffix('.json')} has format {meta.get('format')!r}; "
                                   f"expected {SAC_FORMAT!r}")
        self.meta = meta
        self.frame_stack = int(meta.get("frame_stack", 1))
        self.obs_dim, self.act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
        layers: list[nn.Module] = []
        width = self.obs_dim * self.frame_stack
        for h in meta["net_arch"]:
            layers += [nn.Linear(width, int(h)), nn.ReLU()]
            width = int(h)
        self.latent_pi = nn.Sequential(*layers)
        self.mu = nn.Linear(width, self.act_dim)
        self.log_std = nn.Linear(width, self.act_dim)
        try:
            state = torch.load(weights, map_location="cpu", weights_only=True)
        except FileNotFoundError as e:
            raise CorruptFileError(f"SAC expert weights {weights} are missing") from e
        except Exception as e:  # noqa: BLE001 - any failure to read is a corrupt file
            raise CorruptFileError(f"cannot read SAC expert weights {weights}: {type(e).__name__}: {e}") from e
        for name in SAC_ACTOR_MODULES:
            module = getattr(self, name)
            sub = {k[len(name) + 1:]: v for k, v in state.items() if k.startswith(name + ".")}
            try:
                module.load_state_dict(sub)
            except RuntimeError as e:
                raise CorruptFileError(f"{weights} does not match its architecture {meta['net_arch']}: {e}") from e
        self._torch = torch
        self._frames: deque[np.ndarray] = deque(maxlen=self.frame_stack)

    def reset(self, env) -> None:
        self._frames.clear()

    def act(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, np.float32)
        if obs.shape != (self.obs_dim,):
            raise ConfigError(f"SAC expert expects observations of shape ({self.obs_dim},), got {obs.shape}")
        if not self._frames:
            self._frames.extend([obs] * self.frame_stack)
        else:
            self._frames.append(obs)
        x = self._torch.from_numpy(np.concatenate(self._frames))[None]
        with self._torch.no_grad():
            a = self._torch.tanh(self.mu(self.latent_pi(x)))[0].numpy()
        return a.astype(np.float32)


def sac_policy_files(embodiment: str, variant: str) -> list[tuple[Path, dict]]:
    """The (weights, meta) pairs of the SAC experts for an env, from ``$IRLBENCH_XMAGICAL_EXPERTS``."""
    root = os.environ.get(EXPERTS_ENV)
    hint = (f"set {EXPERTS_ENV} to a folder holding <embodiment>-<variant>/policy_<k>.pt and .json "
            "(SAC actors trained on the env reward, see tasks/xmagical/experts.py), or use the 'scripted' "
            "demonstrator; the paper profile's trainer writes them")
    if not root:
        raise ConfigError(f"SAC experts for {embodiment}-{variant} need {EXPERTS_ENV}: {hint}")
    folder = Path(root) / f"{embodiment}-{variant}"
    metas = sorted(folder.glob("policy_*.json"))
    if not metas:
        raise ConfigError(f"no SAC experts in {folder}: {hint}")
    out = []
    for m in metas:
        try:
            meta = json.loads(m.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise CorruptFileError(f"SAC expert description {m} is unreadable: {e}") from e
        out.append((m.with_suffix(".pt"), meta))
    return out


def load_sac_expert(embodiment: str, variant: str, seed: int) -> SACExpert:
    """The SAC expert for episode ``seed``: policy ``seed % n`` of the n found."""
    files = sac_policy_files(embodiment, variant)
    weights, meta = files[seed % len(files)]
    return SACExpert(weights, meta)
