name: default
version: 1
episodes: 100
summary: >-
  Today's task in the paper's five media, drawn per episode: the calibration is off by about
  1-2 mm and the target must be found in the image, but the needle is visible and nothing moves.
overrides:
  env: {randomize_medium: true}
