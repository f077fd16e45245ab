name: moving_target
version: 1
episodes: 100
summary: >-
  Respiration-like tissue motion (0.2-0.33 Hz): the supports of the tissue block move by a few
  millimetres, the embedded target moves with them, off and along the needle's fixed axis, so
  the tip is within the tolerance only part of each breath (Moreira et al. 2015: 1.05 mm under
  motion, 0.42 mm without).
base: [default]
overrides:
  tissue_motion: {amplitude_mm: [1.0, 3.0]}
