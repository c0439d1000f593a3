"""The TCC loss against a slow loop-by-loop reference written from spec §2.2, plus its behaviour."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import torch

from irlbench.methods.nets.tcc import LOSS_TYPES, SIMILARITIES, scaled_similarity, tcc_loss
from irlbench.tasks.errors import ConfigError, ShapeError


def reference_tcc(embs: np.ndarray, idxs: np.ndarray, lens: np.ndarray, *, loss_type: str, similarity: str,
                  temperature: float, normalize_embeddings: bool, normalize_indices: bool,
                  variance_lambda: float = 0.001, huber_delta: float = 0.1, label_smoothing: float = 0.1) -> float:
    """Deterministic TCC, one ordered pair and one query frame at a time, in plain Python floats."""
    B, T, D = embs.shape

    def sim(a: list[float], b: list[float]) -> float:
        if similarity == "l2":
            s = -sum((a[d] - b[d]) ** 2 for d in range(D))
        else:
            s = sum(a[d] * b[d] for d in range(D))
        if not normalize_embeddings:
            s /= D
        return s / temperature

    def softmax(z: list[float]) -> list[float]:
        m = max(z)
        e = [math.exp(x - m) for x in z]
        return [x / sum(e) for x in e]

    losses = []
    for i in range(B):
        y = [float(idxs[i][l]) / (float(lens[i]) if normalize_indices else 1.0) for l in range(T)]
        for j in range(B):
            if i == j:
                continue
            for t in range(T):
                u_t = list(embs[i][t])
                alpha = softmax([sim(u_t, list(embs[j][k])) for k in range(T)])
                v_tilde = [sum(alpha[k] * embs[j][k][d] for k in range(T)) for d in range(D)]
                logits = [sim(v_tilde, list(embs[i][l])) for l in range(T)]
                beta = softmax(logits)
                if loss_type == "classification":
                    m = max(logits)
                    log_z = m + math.log(sum(math.exp(x - m) for x in logits))
                    target = [(1 - label_smoothing) * (l == t) + label_smoothing / T for l in range(T)]
                    losses.append(-sum(target[l] * (logits[l] - log_z) for l in range(T)))
                    continue
                mu = sum(beta[l] * y[l] for l in range(T))
                err = mu - y[t]
                if loss_type == "regression_mse":
                    losses.append(err ** 2)
                elif loss_type == "regression_mse_var":
                    var = sum(beta[l] * (y[l] - mu) ** 2 for l in range(T))
                    losses.append(err ** 2 / var + variance_lambda * math.log(var))
                elif loss_type == "regression_huber":
                    a = abs(err)
                    losses.append(0.5 * a ** 2 if a <= huber_delta else huber_delta * (a - 0.5 * huber_delta))
    return sum(losses) / len(losses)


def random_batch(seed: int, B: int = 3, T: int = 5, D: int = 4, normalize: bool = False):
    rng = np.random.default_rng(seed)
    embs = rng.normal(size=(B, T, D))
    if normalize:
        embs /= np.linalg.norm(embs, axis=-1, keepdims=True)
    lens = rng.integers(T, 40, size=B)
    idxs = np.stack([np.sort(rng.choice(n, size=T, replace=False)) for n in lens])
    return embs, idxs, lens


@pytest.mark.parametrize("normalize_indices", [True, False])
@pytest.mark.parametrize("normalize_embeddings", [False, True])
@pytest.mark.parametrize("similarity", SIMILARITIES)
@pytest.mark.parametrize("loss_type", LOSS_TYPES)
def test_matches_loop_reference(loss_type: str, similarity: str, normalize_embeddings: bool,
                                normalize_indices: bool) -> None:
    embs, idxs, lens = random_batch(seed=len(loss_type) + 7 * normalize_embeddings, normalize=normalize_embeddings)
    # A high temperature keeps every softmax soft, so all terms of the loss matter.
    opts = dict(loss_type=loss_type, similarity=similarity, temperature=0.7,
                normalize_embeddings=normalize_embeddings, normalize_indices=normalize_indices)
    got = tcc_loss(torch.from_numpy(embs), torch.from_numpy(idxs), torch.from_numpy(lens), **opts).item()
    want = reference_tcc(embs, idxs, lens, **opts)
    assert got == pytest.approx(want, rel=1e-9, abs=1e-12)


def test_similarity_is_divided_by_dimension_only_without_normalisation() -> None:
    x, y = torch.randn(3, 8, dtype=torch.float64), torch.randn(4, 8, dtype=torch.float64)
    raw = scaled_similarity(x, y, "l2", 1.0, normalize_embeddings=True)
    assert torch.allclose(raw, -torch.cdist(x, y) ** 2)
    assert torch.allclose(scaled_similarity(x, y, "l2", 0.5, normalize_embeddings=False), raw / 8 / 0.5)
    assert torch.allclose(scaled_similarity(x, y, "cosine", 1.0, normalize_embeddings=True), x @ y.T)


def line_embeddings(positions: np.ndarray, dim: int = 4) -> torch.Tensor:
    """Points along one direction of R^dim: (T,) positions → (T, dim)."""
    e = np.zeros((len(positions), dim))
    e[:, 0] = positions
    return torch.from_numpy(e)


@pytest.mark.parametrize("loss_type", ["regression_mse", "regression_huber"])
def test_identical_well_separated_sequences_give_near_zero_loss(loss_type: str) -> None:
    T = 20
    seq = line_embeddings(np.arange(T) * 3.0)  # neighbours 3 apart: sharp soft matches
    embs = torch.stack([seq, seq])
    idxs = torch.arange(T).expand(2, T)
    loss = tcc_loss(embs, idxs, torch.tensor([T, T]), loss_type=loss_type).item()
    assert loss < 1e-8


@pytest.mark.parametrize("loss_type", ["regression_mse", "regression_mse_var", "regression_huber"])
def test_time_shuffled_embeddings_give_larger_loss(loss_type: str) -> None:
    # Two videos sampled at different times along the same smooth path: a soft match lands on
    # embedding neighbours, which are temporal neighbours only while embeddings follow time.
    rng = np.random.default_rng(3)
    T = 24
    times = [np.sort(rng.uniform(0, 1, T)) for _ in range(2)]
    aligned = torch.stack([line_embeddings(t * 6.0) for t in times])
    shuffled = torch.stack([e[torch.from_numpy(rng.permutation(T))] for e in aligned])
    idxs = torch.from_numpy(np.stack([np.round(t * 99).astype(np.int64) for t in times]))
    lens = torch.tensor([100, 100])
    opts = dict(loss_type=loss_type, temperature=0.1)
    good, bad = tcc_loss(aligned, idxs, lens, **opts).item(), tcc_loss(shuffled, idxs, lens, **opts).item()
    assert good > 0 and bad > 2.5 * good  # measured ratios: mse ~50x, huber ~25x, mse_var ~3x


def test_classification_ignores_time_order() -> None:
    # It scores landing exactly on the query frame, not how far away in time a miss lands.
    rng = np.random.default_rng(3)
    embs = torch.from_numpy(rng.normal(size=(2, 10, 4)))
    shuffled = embs[:, torch.from_numpy(rng.permutation(10))]
    idxs, lens = torch.arange(10).expand(2, 10), torch.tensor([10, 10])
    a = tcc_loss(embs, idxs, lens, loss_type="classification").item()
    assert a == pytest.approx(tcc_loss(shuffled, idxs, lens, loss_type="classification").item(), rel=1e-12)


@pytest.mark.parametrize("similarity", SIMILARITIES)
@pytest.mark.parametrize("loss_type", LOSS_TYPES)
def test_gradients_are_finite_and_nonzero(loss_type: str, similarity: str) -> None:
    torch.manual_seed(0)
    embs = torch.randn(4, 16, 32, requires_grad=True)
    idxs = torch.sort(torch.randperm(60)[:16]).values.expand(4, 16)
    loss = tcc_loss(embs, idxs, torch.full((4,), 60), loss_type=loss_type, similarity=similarity)
    loss.backward()
    assert torch.isfinite(loss) and torch.isfinite(embs.grad).all()
    assert embs.grad.abs().sum() > 0


def test_float32_matches_float64() -> None:
    embs, idxs, lens = random_batch(seed=5, B=4, T=30, D=16)
    args = (torch.from_numpy(idxs), torch.from_numpy(lens))
    lo = tcc_loss(torch.from_numpy(embs).float(), *args).item()
    hi = tcc_loss(torch.from_numpy(embs), *args).item()
    assert lo == pytest.approx(hi, rel=1e-4)


def test_bad_options_and_shapes_are_clear_errors() -> None:
    embs, idxs, lens = (torch.from_numpy(a) for a in random_batch(seed=0))
    with pytest.raises(ConfigError, match=re.escape("unknown TCC loss 'mse'; known: regression_mse, ")):
        tcc_loss(embs, idxs, lens, loss_type="mse")
    with pytest.raises(ConfigError, match="unknown TCC similarity 'dot'; known: l2, cosine"):
        tcc_loss(embs, idxs, lens, similarity="dot")
    with pytest.raises(ConfigError, match="temperature must be > 0"):
        tcc_loss(embs, idxs, lens, temperature=0.0)
    with pytest.raises(ShapeError, match=re.escape("B >= 2 videos, got (1, 5, 4)")):
        tcc_loss(embs[:1], idxs[:1], lens[:1])
    with pytest.raises(ShapeError, match=re.escape("idxs must be (3, 5)")):
        tcc_loss(embs, idxs[:, :4], lens)
