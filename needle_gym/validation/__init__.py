"""Validation: analytic and statistical checks shared by the tests and the scripts.

- :mod:`.physics`: FEM patch test, uniaxial strain, bar modes, stability, mesh convergence.
- :mod:`.ultrasound`: speckle statistics, PSF widths, needle contrast, reverberation spacing.
"""
