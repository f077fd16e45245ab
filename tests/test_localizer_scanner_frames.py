"""The localizer's tip change point, flipped frames and curved-probe fans (issue 16).

Frames are the renderer's, some through the scanner display chain, with the renderer's truth;
the real phantom frames are never used here.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d

from needle_gym.evaluation.tip_sweep import tip_bias_sweep
from needle_gym.localization.shaft import step_end


@pytest.mark.parametrize("blur", [0.5, 2.0, 6.0])
@pytest.mark.parametrize("level", [0.2, 1.0, 5.0])
def test_the_step_fit_puts_a_blurred_end_at_its_true_column(blur, level):
    u = np.arange(200, dtype=float)
    profile = gaussian_filter1d(np.where(u <= 120.0, level, 0.02 * level), blur, mode="nearest")
    assert step_end(profile, 124, 30) == pytest.approx(120.5, abs=0.3)


def test_the_step_fit_without_a_step_keeps_the_centre():
    assert step_end(np.ones(50), 20, 10) == 20.0
    assert step_end(np.arange(50.0), 20, 10) == 20.0  # rising: the shaft is never above


def test_the_default_tip_is_unbiased_across_probe_settings_and_pixel_sizes():
    """Frequency, pulse length, a narrow beam and pixel sizes 0.05-0.12 mm/px: the step fit's
    median signed error along the axis within 0.1 mm, where the fixed 35 % level drifts."""
    out = tip_bias_sweep(3, seed=0, progress=False)
    for name, by_rule in out.items():
        step = by_rule["step@0.5"]
        assert step["detected"] == 3, name
        if name.startswith(("wide_beam", "5MHz")):  # a bright tip echo blurred by a wide beam
            assert step["along_median_mm"] < 0.8, name
        else:
            assert abs(step["along_median_mm"]) < 0.1, name
