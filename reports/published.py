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
    # Appendix G: env reward >= GraphIRL > XIRL > TCN on the state Pusher (final success).
    "fig15": (("env_reward", ">=", "graphirl"), ("graphirl", ">", "xirl"), ("xirl", ">", "tcn")),
}
"""The method orderings the paper reports, as ``(a, relation, b)``; reports check ours against them."""
