"""The results summary: one row per paper claim tested, across every protocol's report under a results folder.

Each report writes its verdicts (``verdicts.json``: ``irlbench.reports.report``); this page gathers them with
the protocol's claim, profile, seeds and version, and links each row to its report:

    irlbench summary --out reports/results --write reports/README.md

A protocol with a claim (``published.CLAIMS``) but no report with verdicts yet is listed as not run, so the page
says what is missing as plainly as what holds. Archived results (``irlbench archive``: older protocol versions,
beside ``out`` in ``archive/``) close the page, one line each with their verdicts counted, labelled as archived.
"""

from __future__ import annotations

import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from irlbench.reports.published import CLAIMS

VERDICTS = "verdicts.json"


def collect(out: Path) -> list[dict[str, Any]]:
    """Every verdict under ``out`` (``<protocol>/<profile>/verdicts.json``), with its protocol record's facts."""
    rows = []
    for path in sorted(Path(out).glob(f"*/*/{VERDICTS}")):
        folder = path.parent
        try:
            verdicts = json.loads(path.read_text())
            record = json.loads((folder / "protocol.json").read_text())
        except (OSError, ValueError) as e:
            rows.append({"protocol": folder.parent.name, "profile": folder.name, "folder": folder,
                         "verdict": f"unreadable ({type(e).__name__}: {e}); rerun irlbench report"})
            continue
        budgets = record.get("budgets", {})
        runs = len(list((folder / "runs").glob("*.json")))
        for v in verdicts:
            rows.append({**v, "folder": folder, "version": record.get("version"), "seeds": budgets.get("seeds"),
                         "runs": runs, "expected_runs": record.get("expected_runs")})
    return rows


def _num(x: Any, fmt: str = ".3f") -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


def _holm(r: dict) -> str:
    """The adjusted p and its family (\"0.016 (of 4)\"); "-" for verdicts written before the correction."""
    return "-" if not r.get("family") else f"{_num(r.get('p_holm'))} (of {r['family']})"


def summary_markdown(out: Path, dest: Path | None = None) -> str:
    """The page (links relative to ``dest``'s folder, or to ``out``)."""
    rows = collect(out)
    base = Path(dest).parent if dest else Path(out)
    lines = ["# Results: the paper's claims, tested", "",
             f"Generated {datetime.now(UTC):%Y-%m-%d %H:%M} UTC by `irlbench summary` from the verdicts each report "
             f"wrote under `{out}`. One row per claim and task: our means (a vs b: the two methods, or one method at "
             "the most vs the fewest demos), the protocol version the runs are of, the seeds per mean, the test's p "
             "(Mann–Whitney U over seeds; `reports/ordering.py`), Holm's adjusted p over the claim's embodiments "
             "in one panel (of how many), and the verdict, read from the adjusted p. *Not testable* rows name why "
             "(both at the floor, too few seeds in yet for the corrected test to reach p < 0.05, or neither "
             "above the zero-action policy at this "
             "budget): they neither support nor contradict the "
             "paper. Every number is at the profile named, far below the paper's budgets; each report lists its "
             "deviations from the paper's protocol.", ""]
    by_protocol: dict[str, list[dict]] = {}
    for r in rows:
        by_protocol.setdefault(r["protocol"], []).append(r)
    for name in sorted(set(CLAIMS) | set(by_protocol)):
        lines += [f"## {name}", ""]
        if name in CLAIMS:
            lines += [f"The paper: {CLAIMS[name]}", ""]
        got = by_protocol.get(name)
        if not got:
            lines += [f"Not run yet with verdicts: `irlbench reproduce {name} --profile small` writes them.", ""]
            continue
        lines += ["| profile | version | seeds | runs | task | claim | ours (a vs b) | n | p | p (Holm) | verdict "
                  "| report |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in got:
            report = os.path.relpath(Path(r["folder"]) / "report.md", base)
            if "claim" not in r:
                lines.append(f"| `{r['profile']}` | - | - | - | - | - | - | - | - | - | {r['verdict']} "
                             f"| [report]({report}) |")
                continue
            ours = f"{_num(r.get('mean_a'))} vs {_num(r.get('mean_b'))}"
            if r.get("most") is not None:
                ours = f"{_num(r['mean_a'])} ({r['most']} demos) vs {_num(r['mean_b'])} ({r['fewest']})"
            runs = f"{r['runs']} of {r['expected_runs']}" if r.get("expected_runs") else str(r["runs"])
            lines.append(f"| `{r['profile']}` | {r.get('version', '-')} | {r.get('seeds', '-')} | {runs} | {r['task']} "
                         f"| {r['claim']} | {ours} "
                         f"| {r.get('n_a', '-')} / {r.get('n_b', '-')} | {_num(r.get('p_value'))} | {_holm(r)} "
                         f"| {r['verdict']} "
                         f"| [report]({report}) |")
        lines.append("")
    lines += _archived(Path(out).parent / "archive", base)
    return "\n".join(lines)


def _archived(archive: Path, base: Path) -> list[str]:
    """One line per archive folder with verdicts: its title (README), its verdicts counted, a link."""
    from collections import Counter

    found = sorted(archive.glob(f"*/{VERDICTS}")) if archive.is_dir() else []
    if not found:
        return []
    lines = ["## Archived results (older protocol versions: not the current protocols' numbers)", ""]
    for path in found:
        folder = path.parent
        readme = folder / "README.md"
        title = readme.read_text().splitlines()[0].lstrip("# ").strip() if readme.is_file() else folder.name
        try:
            counts = Counter(v.get("verdict", "?").split(" (")[0] for v in json.loads(path.read_text()))
            said = ", ".join(f"{k}: {n}" for k, n in sorted(counts.items()))
        except (OSError, ValueError, AttributeError) as e:
            said = f"verdicts unreadable ({type(e).__name__})"
        link = os.path.relpath(folder / "report.md", base)
        lines.append(f"- [{title}]({link}): {said}")
    return [*lines, ""]


def write_summary(out: Path, dest: Path) -> Path:
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    tmp.write_text(summary_markdown(out, dest) + "\n")
    os.replace(tmp, dest)
    return dest
