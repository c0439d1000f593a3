"""SAC experts trained on the env reward, saved as plain actor weights for the tasks to load.

Appendix C.1: the paper's X-MAGICAL demos come from five uniquely seeded SAC policies per
embodiment, trained on the environment reward (2M steps each), 200 rollouts from each. This
trains such policies with the same SAC as every run (``irlbench.protocols.rl``) and writes them where
``irlbench.tasks.xmagical.experts`` reads them::

    <root>/<embodiment>-<variant>/policy_<k>.pt    # the actor's state_dict (weights only)
    <root>/<embodiment>-<variant>/policy_<k>.json  # architecture and provenance

Set ``IRLBENCH_XMAGICAL_EXPERTS=<root>`` and use demonstrator ``sac``.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path

import torch

from irlbench.protocols.rl import train_sac
from irlbench.protocols.spec import RLConfig, versions
from irlbench.tasks.xmagical.experts import SAC_ACTOR_MODULES, SAC_FORMAT

ACTOR_KEYS = tuple(f"{name}." for name in SAC_ACTOR_MODULES)  # the state_dict entries the loader reads


def save_actor(agent, pt: Path, meta: dict) -> Path:
    """Write a stable-baselines3 SAC agent's actor as ``pt`` (weights only) plus ``pt.json``."""
    state = {k: v.detach().cpu() for k, v in agent.policy.actor.state_dict().items() if k.startswith(ACTOR_KEYS)}
    torch.save(state, pt.with_suffix(".pt.tmp"))
    os.replace(pt.with_suffix(".pt.tmp"), pt)
    net_arch = [m.out_features for m in agent.policy.actor.latent_pi if isinstance(m, torch.nn.Linear)]
    doc = {"format": SAC_FORMAT, "obs_dim": int(agent.observation_space.shape[0]),
           "act_dim": int(agent.action_space.shape[0]), "net_arch": net_arch, "frame_stack": 1, **meta}
    pt.with_suffix(".json").write_text(json.dumps(doc, indent=1, default=str))
    return pt


def train_sac_expert(spec: str, k: int, rl: RLConfig, root: Path,
                     on_eval: Callable[[dict], None] | None = None) -> Path:
    """Train expert ``k`` (seed ``k``) of ``spec`` on the env reward; returns its ``.pt`` path."""
    from irlbench.methods.env_reward import EnvRewardConfig, EnvRewardModel
    from irlbench.tasks import get_task

    task = get_task(spec)
    tspec = task.resolve(spec)
    folder = Path(root) / f"{tspec.embodiment}-{tspec.variant}"
    folder.mkdir(parents=True, exist_ok=True)
    agents: list = []
    # The expert files hold a torch actor's weights (SAC_FORMAT), which only the sb3 backend has.
    rl = dataclasses.replace(rl, backend="sb3")
    curve, timings = train_sac(lambda: task.make_env(tspec), EnvRewardModel(EnvRewardConfig()), rl, seed=k,
                               on_eval=on_eval, on_trained=agents.append)
    return save_actor(agents[0], folder / f"policy_{k}.pt",
                      {"seed": k, "spec": str(tspec), "env_steps": rl.total_steps, "final_score": curve[-1]["score"],
                       "final_success": curve[-1]["success"], "timings": timings, "versions": versions()})
