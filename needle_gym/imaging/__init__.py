"""Imaging: the synthetic B-mode renderer.

- :mod:`.renderer`: :class:`UltrasoundRenderer`, the frame of the deformed tissue and the needle.
- :mod:`.field`: the scatterer field and the PSF splatting on a fixed grid.
- :mod:`.needle_echo`: the needle's specular echo, reverberation, comet tail and shadow.
- :mod:`.scanner_look`: a scanner's display chain over rendered frames (margins, text, ruler,
  sector edges, mirroring, gain / TGC / dynamic range, speckle reduction, compounding).
"""

from __future__ import annotations

from needle_gym.imaging.field import axial_fwhm_mm, lateral_fwhm_mm
from needle_gym.imaging.needle_echo import elevation_weight, needle_echo_amplitude
from needle_gym.imaging.renderer import RenderTruth, UltrasoundRenderer

__all__ = ["RenderTruth", "UltrasoundRenderer", "axial_fwhm_mm", "elevation_weight",
           "lateral_fwhm_mm", "needle_echo_amplitude"]
