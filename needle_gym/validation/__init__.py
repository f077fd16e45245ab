"""Validation: analytic and statistical checks shared by the tests and the scripts.

- :mod:`.physics`: FEM patch test, uniaxial strain, bar modes, stability, mesh convergence.
- :mod:`.coupled`: the tissue and the needle together (stability under random commands, the
  puncture force, the step time) and :func:`~.coupled.run_checks`, every physics check with
  its limit.
- :mod:`.ultrasound`: speckle statistics, PSF widths, needle contrast, reverberation spacing,
  :func:`~.ultrasound.run_checks` and the media gallery.
- :mod:`.deflection`: the bevel tip's lateral drift against depth per medium, measured on the
  simulator, and its figure against the published anchors (``docs/tip_deflection.png``).
"""
