"""The GraphIRL paper's published numbers and claims (reference/published_results.md).

Only Figure 15's final numbers are stated in the appendix text; for the other figures the
paper's claim is the target, and reports quote it beside our numbers.
"""

from __future__ import annotations

PUBLISHED: dict[str, dict[str, float]] = {
    # Appendix G, Figure 15: MuJoCo state Pusher, randomised goal, 5 seeds.
    "fig15": {"env_reward": 0.6133, "graphirl": 0.455, "xirl": 0.125, "tcn": 0.005},
}

CLAIMS: dict[str, str] = {
    "fig13": "GraphIRL outperforms TCN and LIFS by significant margins and is comparable to XIRL (appendix D).",
    "xmagical-cross-env": "GraphIRL is markedly more robust to visual diversity than XIRL, TCN and LIFS (main paper).",
    "fig14": "XIRL on Reach degrades significantly with fewer demos; where success is low (Push, Peg in Box) the "
             "trend is inconsistent (appendix F).",
    "fig15": "GraphIRL is slightly below the env reward and far above the vision baselines (appendix G).",
}

ORDERINGS: dict[str, tuple[tuple[str, str, str], ...]] = {
    # Appendix D: GraphIRL comparable to XIRL, both well above TCN and LIFS, per embodiment (Standard, Diverse).
    "fig13": (("graphirl", "~", "xirl"), ("graphirl", ">", "tcn"), ("graphirl", ">", "lifs"),
              ("xirl", ">", "tcn"), ("xirl", ">", "lifs")),
    # Main paper: trained on Standard, tested on Diverse, GraphIRL above every vision baseline.
    "xmagical-cross-env": (("graphirl", ">", "xirl"), ("graphirl", ">", "tcn"), ("graphirl", ">", "lifs")),
    # Appendix G: env reward >= GraphIRL > XIRL > TCN on the state Pusher (final success).
    "fig15": (("env_reward", ">=", "graphirl"), ("graphirl", ">", "xirl"), ("xirl", ">", "tcn")),
}
"""The method orderings the paper reports, as ``(a, relation, b)`` (``reports.ordering``: ``>``, ``>=``, ``~``
comparable); reports check ours against them, task by task."""

TRENDS: dict[str, tuple[tuple[str, str, str], ...]] = {
    # Appendix F: XIRL on Reach degrades significantly with fewer demos; GraphIRL's success does not.
    "fig14": (("xirl", "xarm/reach", "degrades"), ("graphirl", "xarm/reach", "flat")),
}
"""The demo-count trends the paper reports, as ``(method, task prefix, "degrades" | "flat")``."""
