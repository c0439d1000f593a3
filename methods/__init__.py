"""Stage 2: methods — reward learners fitted on demos, and the reward models they produce."""

from irlbench.methods.base import ObsBatch, RewardLearner, RewardModel
from irlbench.methods.registry import get_learner, load_model, names

__all__ = ["ObsBatch", "RewardLearner", "RewardModel", "get_learner", "load_model", "names"]
