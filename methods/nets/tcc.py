"""Temporal Cycle-Consistency (TCC) loss, deterministic matching, as pure functions (spec §2.2).

Dwibedi et al., "Temporal Cycle-Consistency Learning", CVPR 2019, arXiv:1904.07846. XIRL and
GraphIRL train their encoders with this same loss (§1.3), so it is written once here.

For every ordered pair of videos (i, j), i != j, each frame u_t of video i finds its soft nearest
neighbour ṽ_t in video j, and ṽ_t is matched back against all frames of video i. The cycle is
consistent when it comes back to frame t. The loss scores how far it lands:

* ``regression_mse``: squared error between the expected time Σ_l β_tl y_l and y_t;
* ``regression_mse_var``: the same, weighted by the inverse variance of the landing time, plus
  ``variance_lambda`` · log variance;
* ``regression_huber``: Huber loss (δ = ``huber_delta``) on the expected time;
* ``classification``: cross-entropy of the cycle-back logits against frame t, label-smoothed.

Time values y are the sampled frame indices, divided by the video's length when
``normalize_indices`` (so videos of different lengths share one [0, 1) time axis).

Shapes, used throughout: B videos, T sampled frames each, D embedding channels,
P = B·(B−1) ordered pairs.

The stochastic-matching variant of the reference is not implemented (no config we reproduce
uses it, §2.2).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from irlbench.tasks.errors import ConfigError, ShapeError

LOSS_TYPES = ("regression_mse", "regression_mse_var", "regression_huber", "classification")
SIMILARITIES = ("l2", "cosine")

_MIN_VARIANCE = 1e-12
"""Floor under the landing-time variance before its log (a cycle that lands on one frame exactly)."""


def check_tcc_options(loss_type: str, similarity: str) -> None:
    """Raise ConfigError naming the valid choices if either option is unknown."""
    if loss_type not in LOSS_TYPES:
        raise ConfigError(f"unknown TCC loss {loss_type!r}; known: {', '.join(LOSS_TYPES)}")
    if similarity not in SIMILARITIES:
        raise ConfigError(f"unknown TCC similarity {similarity!r}; known: {', '.join(SIMILARITIES)}")


def scaled_similarity(x: torch.Tensor, y: torch.Tensor, similarity: str, temperature: float,
                      normalize_embeddings: bool) -> torch.Tensor:
    """Similarity logits between two sets of embeddings.

    ``l2``: −‖x − y‖²; ``cosine``: x·y (a cosine when the embeddings are unit-norm). When the
    embeddings are not L2-normalised the similarity is divided by D, which keeps the logits of
    wide embeddings in a trainable range (§2.2); then by the softmax temperature.

    Args:
        x: (..., M, D).
        y: (..., K, D), same leading dims.
        similarity: ``"l2"`` or ``"cosine"``.
        temperature: softmax temperature τ > 0.
        normalize_embeddings: whether x and y are already unit-norm (then no division by D).

    Returns:
        (..., M, K) logits.
    """
    dot = x @ y.transpose(-1, -2)
    if similarity == "l2":
        # ‖x‖² + ‖y‖² − 2x·y is O(M·K) memory rather than O(M·K·D); clamp float round-off below 0.
        sq = (x * x).sum(-1)[..., :, None] + (y * y).sum(-1)[..., None, :] - 2.0 * dot
        sim = -sq.clamp_min(0.0)
    elif similarity == "cosine":
        sim = dot
    else:
        raise ConfigError(f"unknown TCC similarity {similarity!r}; known: {', '.join(SIMILARITIES)}")
    if not normalize_embeddings:
        sim = sim / x.shape[-1]
    return sim / temperature


def cycle_back_logits(u: torch.Tensor, v: torch.Tensor, similarity: str, temperature: float,
                      normalize_embeddings: bool) -> torch.Tensor:
    """Cycle u → v → u for a batch of sequence pairs (§2.2 steps 1–3).

    Args:
        u: (P, T, D) query sequences (video i of each pair).
        v: (P, T, D) candidate sequences (video j of each pair).

    Returns:
        (P, T, T) logits ℓ[p, t, l] = sim(ṽ_t, u_l), where ṽ_t = Σ_k softmax_k sim(u_t, v_k) v_k.
    """
    alpha = torch.softmax(scaled_similarity(u, v, similarity, temperature, normalize_embeddings), dim=-1)
    v_tilde = alpha @ v  # (P, T, D) soft nearest neighbours of u's frames in v
    return scaled_similarity(v_tilde, u, similarity, temperature, normalize_embeddings)


def regression_loss(logits: torch.Tensor, times: torch.Tensor, loss_type: str, *,
                    variance_lambda: float = 0.001, huber_delta: float = 0.1) -> torch.Tensor:
    """Regression on the time the cycle lands at (§2.2 step 5).

    Args:
        logits: (P, T, T) cycle-back logits; row t belongs to query frame t.
        times: (P, T) time value y_l of each query frame.
        loss_type: ``regression_mse``, ``regression_mse_var`` or ``regression_huber``.

    Returns:
        Scalar: mean over pairs and query frames.
    """
    beta = torch.softmax(logits, dim=-1)  # (P, T, T)
    mu = (beta * times[:, None, :]).sum(-1)  # (P, T) expected landing time
    target = times  # frame t's own time y_t
    if loss_type == "regression_mse":
        return ((mu - target) ** 2).mean()
    if loss_type == "regression_mse_var":
        var = (beta * (times[:, None, :] - mu[..., None]) ** 2).sum(-1)  # (P, T)
        log_var = torch.log(var.clamp_min(_MIN_VARIANCE))
        return (torch.exp(-log_var) * (mu - target) ** 2 + variance_lambda * log_var).mean()
    if loss_type == "regression_huber":
        return F.huber_loss(mu, target, delta=huber_delta)
    raise ConfigError(f"{loss_type!r} is not a TCC regression loss; known: "
                      f"{', '.join(t for t in LOSS_TYPES if t.startswith('regression'))}")


def classification_loss(logits: torch.Tensor, label_smoothing: float = 0.1) -> torch.Tensor:
    """Cross-entropy of the cycle-back logits against the query frame's own position.

    Args:
        logits: (P, T, T); the label of row t is t.
        label_smoothing: labels become (1 − ε)·onehot + ε/T.

    Returns:
        Scalar: mean over pairs and query frames.
    """
    P, T, _ = logits.shape
    labels = torch.arange(T, device=logits.device).expand(P, T)
    return F.cross_entropy(logits.reshape(P * T, T), labels.reshape(P * T), label_smoothing=label_smoothing)


def tcc_loss(embs: torch.Tensor, idxs: torch.Tensor, seq_lens: torch.Tensor, *,
             loss_type: str = "regression_mse", similarity: str = "l2", temperature: float = 0.1,
             normalize_embeddings: bool = False, normalize_indices: bool = True,
             variance_lambda: float = 0.001, huber_delta: float = 0.1,
             label_smoothing: float = 0.1) -> torch.Tensor:
    """Deterministic TCC loss over all ordered pairs of a batch of videos (§2.2).

    Args:
        embs: (B, T, D) embeddings of T sampled frames of each of B >= 2 videos.
        idxs: (B, T) the sampled frame indices (the time axis of each video).
        seq_lens: (B,) each video's full length L_b (divides the indices when ``normalize_indices``).
        loss_type: one of ``LOSS_TYPES``.
        similarity: one of ``SIMILARITIES``.
        temperature: softmax temperature τ of both soft matches.
        normalize_embeddings: the embeddings are unit-norm (then the similarity is not divided by D).
        normalize_indices: use y = s / L rather than the raw index s as time.
        variance_lambda: weight of the log-variance term of ``regression_mse_var``.
        huber_delta: δ of ``regression_huber``.
        label_smoothing: ε of ``classification``.

    Returns:
        The scalar loss, differentiable in ``embs``.

    Raises:
        ConfigError: unknown ``loss_type`` or ``similarity``, or temperature <= 0.
        ShapeError: fewer than 2 videos, or mismatched shapes.
    """
    check_tcc_options(loss_type, similarity)
    if temperature <= 0:
        raise ConfigError(f"the TCC softmax temperature must be > 0, got {temperature}")
    if embs.ndim != 3 or embs.shape[0] < 2:
        raise ShapeError(f"tcc_loss needs embeddings (B, T, D) with B >= 2 videos, got {tuple(embs.shape)}")
    B, T, _ = embs.shape
    if tuple(idxs.shape) != (B, T) or tuple(seq_lens.shape) != (B,):
        raise ShapeError(f"tcc_loss got embeddings {tuple(embs.shape)}, so idxs must be {(B, T)} and seq_lens "
                         f"{(B,)}; got {tuple(idxs.shape)} and {tuple(seq_lens.shape)}")

    times = idxs.to(embs.dtype)
    if normalize_indices:
        times = times / seq_lens.to(embs.dtype)[:, None]

    # All ordered pairs (i, j), i != j, stacked along a pair axis so one batched matmul does them all.
    i, j = torch.where(~torch.eye(B, dtype=torch.bool, device=embs.device))
    logits = cycle_back_logits(embs[i], embs[j], similarity, temperature, normalize_embeddings)  # (P, T, T)

    if loss_type == "classification":
        return classification_loss(logits, label_smoothing)
    return regression_loss(logits, times[i], loss_type, variance_lambda=variance_lambda, huber_delta=huber_delta)
