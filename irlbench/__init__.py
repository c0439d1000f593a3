"""irlbench: a benchmark and reproduction harness for learning rewards from demonstration videos.

This package is only the command line (``irlbench.cli``); the stages are the packages
``tasks``, ``methods``, ``protocols`` and ``reports``.
"""
