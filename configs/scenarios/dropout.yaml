name: dropout
version: 1
episodes: 100
summary: >-
  Lost frames (the scanner's stream drops them) and localizer misses on frames that arrived:
  the trackers predict through the gaps, on the encoder for the tip and on nothing for the target.
base: [default]
overrides:
  env: {frame_drop_prob: 0.3, localizer_miss_prob: 0.3}
