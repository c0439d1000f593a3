"""X-MAGICAL SweepToTop on pymunk 7 and gymnasium (spec §5; GraphIRL appendix C).

A reimplementation of the ``SweepToTop`` task of X-MAGICAL (``x-magical`` 0.0.4, Zakka et al. 2021), checked
against the original by ``irlbench agreement xmagical`` (the tool ``irlbench.tools.xmagical_agreement``, which
builds the original in its own venv; results in ``reports/agreement/xmagical.md``).

Modules:

* ``entities``: constants, embodiment and debris geometry, colours (pure numpy; no pymunk);
* ``physics``: the pymunk world (arena, robot with its control body, debris with ground friction);
* ``render``: a small numpy rasteriser for the allocentric view, at any image size;
* ``sweep_to_top``: the gymnasium env ``SweepToTopEnv`` and the task ``SweepToTopTask``;
* ``controller`` / ``experts``: scripted experts (pure numpy; the agreement probe loads ``controller.py`` by
  path inside the original's venv) and the loader of SAC experts.

Importing this package imports nothing heavy; pymunk is loaded by ``physics``.
"""
