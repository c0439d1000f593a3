"""The offline reward check of a protocol's report, kept as data beside its results.

One row per fitted reward (task, method, demo count): Kendall's τ between the reward and time on
16 fresh successful demos. Fitted models live in the results' ``cache/`` folder, which is not
committed and may be cleared; the τ a report measured must not vanish with it. So the rows are
written to ``offline_check.json`` in the protocol's results folder, and the next report

* keeps a stored row while its fit is still one of the results' fits (measured once, never again),
* measures the rows it lacks from the models still in the cache (when measuring is on), and
* drops rows whose fit no run of the folder uses any more.

A row records which check produced it (``check``) and when (``measured``); ``spread`` (the embedding's
relative spread, ``irlbench.reports.reward_curves.embedding_spread``) is None for rows measured before it existed
and for rewards without an embedding.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from irlbench.methods.registry import load_model
from irlbench.reports.figures import in_order
from irlbench.reports.reward_curves import kendall_tau_on_demos
from irlbench.tasks.errors import ConfigError

OFFLINE_FILE = "offline_check.json"
CHECK = "kendall-tau-vs-time, 16 fresh successful demos, seed 100000"
"""Names the measurement; a stored row made by another check is measured again where its model is cached."""

FIELDS: dict[str, type | tuple[type, ...]] = {
    "task": str, "method": str, "demos": int, "demonstrator": str, "fit_key": str,
    "tau_mean": (int, float), "tau_min": (int, float), "n": int, "check": str, "measured": str,
}

Key = tuple[str, str, int]


def load_rows(folder: Path) -> dict[Key, dict[str, Any]]:
    """The stored rows of ``folder/offline_check.json`` by (task, method, demos); {} when there is none.

    Raises:
        ConfigError: the file is not JSON or a row lacks a field or has one of the wrong type; the
            message names the file and the row, and says how to recover.
    """
    path = Path(folder) / OFFLINE_FILE
    if not path.exists():
        return {}
    fix = (f"mend or delete {path}: deleting it measures every row again from the models in the cache, and loses the "
           "rows whose model is no longer there")
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path} is not readable JSON ({e}); {fix}") from e
    rows = doc.get("rows") if isinstance(doc, dict) else None
    if not isinstance(rows, list):
        raise ConfigError(f"{path} has no list of 'rows'; {fix}")
    out: dict[Key, dict[str, Any]] = {}
    for i, row in enumerate(rows):
        bad = [k for k, t in FIELDS.items() if not isinstance(row, dict) or not isinstance(row.get(k), t)
               or isinstance(row.get(k), bool)]
        if isinstance(row, dict) and row.get("spread") is not None and (
                not isinstance(row["spread"], int | float) or isinstance(row["spread"], bool)):
            bad.append("spread")
        if bad:
            raise ConfigError(f"{path} row {i} lacks or mistypes {', '.join(bad)}; {fix}")
        out[(row["task"], row["method"], row["demos"])] = row
    return out


def save_rows(folder: Path, rows: Iterable[dict[str, Any]]) -> Path:
    """Write the rows (sorted by key) to ``folder/offline_check.json``; returns its path."""
    path = Path(folder) / OFFLINE_FILE
    ordered = sorted(rows, key=lambda r: (r["task"], r["method"], r["demos"]))
    doc = {"about": "Offline reward check of this folder's fitted rewards (reports/offline.py); pandas: "
                    "pd.DataFrame(json.load(f)['rows'])", "rows": ordered}
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(doc, indent=1, allow_nan=True) + "\n")
    tmp.replace(path)
    return path


def fits_of(results: Iterable) -> dict[Key, list[tuple[str, dict]]]:
    """Each fitted reward's (fit_key, run spec) pairs, in the results' order, by (task, method, demos)."""
    fits: dict[Key, list[tuple[str, dict]]] = {}
    for res in results:
        if not res.spec.get("demos"):
            continue
        key = (res.spec["task"], res.spec["method"], int(res.spec["demos"]["n"]))
        fit_key = res.reward_model["fit_key"]
        if fit_key not in [k for k, _ in fits.get(key, [])]:
            fits.setdefault(key, []).append((fit_key, res.spec))
    return fits


def offline_check(results: Sequence, out: Path, folder: Path, measure: bool = True
                  ) -> tuple[list[dict[str, Any]], dict[Key, tuple[Path, dict]]]:
    """The offline check's rows for a protocol's results, and where their reward models are still cached.

    Args:
        results: the protocol's run results (``irlbench.protocols.runner.iter_results``).
        out: the results root, whose ``cache/models`` holds the fitted models.
        folder: the protocol's results folder, where ``offline_check.json`` is read and written.
        measure: measure the rows that are not stored, from the cached models; False: stored rows only.

    Returns:
        ``(rows, cached)``: one row per fitted reward that has one (stored or measured now), and per
        (task, method, demos) the model folder of the first cached one of its fits with that fit's run spec
        (load it with ``irlbench.methods.registry.load_model``). Only the models measured now are loaded.
    """
    stored = load_rows(folder)
    rows: dict[Key, dict[str, Any]] = {}
    cached: dict[Key, tuple[Path, dict]] = {}
    cached_fit: dict[Key, str] = {}
    for key, fits in fits_of(results).items():
        keys = [k for k, _ in fits]
        row = stored.get(key)
        if row is not None and row["fit_key"] in keys and row["check"] == CHECK:
            rows[key] = row
        for fit_key, spec in fits:
            mfolder = Path(out) / "cache" / "models" / f"{key[1]}-{fit_key}"
            if (mfolder / "model.json").exists():
                cached[key], cached_fit[key] = (mfolder, spec), fit_key
                break
        if key not in rows and measure and key in cached:
            mfolder, spec = cached[key]
            demos = spec["demos"]
            tau = kendall_tau_on_demos(load_model(mfolder), key[0], demos["demonstrator"],
                                       views=tuple(demos["views"]), image_size=demos["image_size"])
            rows[key] = {"task": key[0], "method": key[1], "demos": key[2], "demonstrator": demos["demonstrator"],
                         "fit_key": cached_fit[key], "tau_mean": tau["tau_mean"],
                         "tau_min": tau["tau_min"], "spread": tau.get("spread"), "n": tau["n"], "check": CHECK,
                         "measured": f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC"}
        elif key not in rows and row is not None and row["fit_key"] in keys:
            rows[key] = row  # made by another check and its model is gone: keep what was measured
    if rows or stored:
        save_rows(folder, rows.values())
    return list(rows.values()), cached


def rows_markdown(rows: Sequence[dict[str, Any]], task_order: Sequence[str], method_order: Sequence[str]
                  ) -> list[str]:
    """The offline check's table, in the protocol's order of tasks and methods, then by demo count."""
    task_rank = {t: i for i, t in enumerate(in_order([r["task"] for r in rows], task_order))}
    method_rank = {m: i for i, m in enumerate(method_order)}
    lines = ["| task | method | demos | demonstrator | τ mean | τ min | spread | measured |",
             "|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (task_rank[r["task"]], method_rank.get(r["method"], len(method_rank)),
                                         r["method"], r["demos"])):
        lines.append(f"| {r['task']} | {r['method']} | {r['demos']} | {r['demonstrator']} | {_f(r['tau_mean'])} "
                     f"| {_f(r['tau_min'])} | {_f(r.get('spread'))} | {r['measured']} |")
    return lines


def _f(x: float | None) -> str:
    if x is None:
        return "-"
    return "nan" if isinstance(x, float) and math.isnan(x) else f"{x:.3f}"
