"""X-MAGICAL SweepToTop on pymunk 7 and gymnasium (spec §5; GraphIRL appendix C).

A reimplementation of the ``SweepToTop`` task of X-MAGICAL (``x-magical`` 0.0.4, Zakka et al. 2021), checked
against the original by ``python -m irlbench.tasks.xmagical.agreement`` (results in ``reports/agreement/xmagical.md``).

Modules:

* ``entities``: constants, embodiment and debris geometry, colours (pure numpy; no pymunk);
* ``physics``: the pymunk world (arena, robot with its control body, debris with ground friction);
* ``render``: a small numpy rasteriser for the allocentric view, at any image size;
* ``sweep_to_top``: the gymnasium env ``SweepToTopEnv`` and the task ``SweepToTopTask``;
* ``controller`` / ``experts``: scripted experts (pure numpy) and the loader of SAC experts;
* ``agreement`` / ``reference_probe``: the comparison with the original, which runs in its own venv
  (``.xmagical-ref-venv``, made by ``agreement`` if missing).

Importing this package imports nothing heavy; pymunk is loaded by ``physics``.
"""
