"""The renderer's gallery: the five media as rows, the three needle states as columns."""

from __future__ import annotations

import numpy as np

from needle_gym.config import MEDIA
from needle_gym.validation.ultrasound import GALLERY_CASES, gallery


def test_ultrasound_gallery_is_a_grid_of_the_five_media():
    img = gallery(scale=0.25)
    # five media as rows, three needle states as columns, each tile a quarter of 640 x 480
    assert img.shape == (len(MEDIA) * 120, len(GALLERY_CASES) * 160, 3)
    assert img.dtype == np.uint8
    rows = img.reshape(len(MEDIA), 120, -1, 3).mean(axis=(1, 2, 3))
    assert MEDIA[0] == "water" and MEDIA[2] == "gelatin"
    assert rows[0] < rows[2]  # water is anechoic, gelatin is not


def test_gallery_is_seeded():
    first = gallery(scale=0.1, seed=3)
    np.testing.assert_array_equal(first, gallery(scale=0.1, seed=3))
    assert not np.array_equal(first, gallery(scale=0.1, seed=4))
