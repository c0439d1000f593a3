"""The regression gate: does a change lower success rates significantly below a committed baseline?

For each (task, method) cell, the final success of each seed is compared with the baseline's
seeds by a one-sided Mann–Whitney U test of "baseline > current + margin". A rank test needs no
normality and copes with the ties and zero variances that success rates produce (every seed at
1.0); the margin keeps a statistically detectable but irrelevant drop from failing CI. With 4
seeds against 4 the smallest attainable p is 1/70 ≈ 0.014, so α = 0.05 can be reached only
when every current seed (plus the margin) falls below every baseline seed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import mannwhitneyu

from irlbench.protocols.records import ProtocolRecord
from irlbench.tasks.errors import ConfigError, CorruptFileError

BASELINE_DIR = Path(__file__).parent / "baselines"
ALPHA = 0.05
MARGIN = 0.1


@dataclass
class GateResult:
    table: pd.DataFrame
    passed: bool

    def render(self) -> str:
        cols = ["task", "method", "n_base", "n_now", "base_mean", "now_mean", "p_value", "verdict"]
        t = self.table[cols].copy()
        for c in ("base_mean", "now_mean"):
            t[c] = t[c].map(lambda v: f"{v:.3f}")
        t["p_value"] = t["p_value"].map(lambda v: "-" if np.isnan(v) else f"{v:.4f}")
        widths = {c: max(len(c), *(len(str(v)) for v in t[c])) for c in cols}
        lines = ["  ".join(c.ljust(widths[c]) for c in cols)]
        lines += ["  ".join(str(row[c]).ljust(widths[c]) for c in cols) for _, row in t.iterrows()]
        verdict = "PASS" if self.passed else "FAIL: success fell significantly below the baseline"
        return "\n".join(lines) + f"\n{verdict} (one-sided Mann-Whitney U, alpha {ALPHA}, margin {MARGIN})"


def baseline_path(protocol: str) -> Path:
    return BASELINE_DIR / f"{protocol}.json"


def cells(finals: pd.DataFrame) -> dict[str, list[float]]:
    """``{"task|method": [final success per seed, by seed]}``."""
    out = {}
    for (task, method), g in finals.sort_values("seed").groupby(["task", "method"]):
        out[f"{task}|{method}"] = [float(v) for v in g.success]
    return out


def write_baseline(proto: ProtocolRecord, profile: str, finals: pd.DataFrame, versions: dict,
                   path: Path | None = None) -> Path:
    """Write the baseline of ``proto`` (the protocol record of the gate's run) from its final successes."""
    path = path or baseline_path(proto.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"protocol": proto.name, "version": proto.version, "fingerprint": proto.fingerprint, "profile": profile,
           "engines": sorted(set(finals["engine"])) if "engine" in finals else [],
           "cells": cells(finals), "versions": versions}
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path


def read_baseline(path: Path) -> dict:
    try:
        doc = json.loads(Path(path).read_text())
        doc["cells"]
    except FileNotFoundError as e:
        raise ConfigError(f"no baseline at {path}; create it with `irlbench regress --update-baseline`") from e
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise CorruptFileError(f"baseline {path} is corrupt ({e}); rewrite it with `irlbench regress "
                               "--update-baseline` on a known-good tree") from e
    return doc


def check_baseline_version(baseline: dict, name: str, version: int, fingerprint: str, path: Path) -> None:
    """A baseline measured on another version of the protocol (another RL engine, say) does not gate this one.

    Raises:
        ConfigError: the versions differ; the message says how to measure a new baseline.
    """
    if baseline.get("fingerprint") not in (None, fingerprint):
        engines = "; ".join(baseline.get("engines", [])) or "an earlier engine"
        raise ConfigError(f"baseline {path} was measured on {name} version {baseline.get('version')} ({engines}); "
                          f"the protocol is now version {version}: measure its baseline on a known-good tree with "
                          "`irlbench regress --update-baseline` and commit it")


def compare(baseline: dict, finals: pd.DataFrame, alpha: float = ALPHA, margin: float = MARGIN) -> GateResult:
    """Compare current final successes with the baseline, cell by cell."""
    now = cells(finals)
    rows = []
    for key in sorted(set(baseline["cells"]) | set(now)):
        task, method = key.split("|")
        base, cur = baseline["cells"].get(key), now.get(key)
        if base is None or cur is None:
            rows.append({"task": task, "method": method, "n_base": len(base or []), "n_now": len(cur or []),
                         "base_mean": float(np.mean(base)) if base else np.nan,
                         "now_mean": float(np.mean(cur)) if cur else np.nan, "p_value": np.nan,
                         "verdict": "missing now" if cur is None else "new (no baseline)"})
            continue
        p = float(mannwhitneyu(base, np.asarray(cur) + margin, alternative="greater", method="exact").pvalue)
        rows.append({"task": task, "method": method, "n_base": len(base), "n_now": len(cur),
                     "base_mean": float(np.mean(base)), "now_mean": float(np.mean(cur)), "p_value": p,
                     "verdict": "REGRESSED" if p < alpha else "ok"})
    table = pd.DataFrame(rows)
    passed = not table.verdict.isin(["REGRESSED", "missing now"]).any()
    return GateResult(table, passed)
