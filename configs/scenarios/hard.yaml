name: hard
version: 1
episodes: 100
summary: >-
  Moving target, misalignment, latency and dropout at once: each alone leaves room to recover,
  together the tracker bridges long gaps on a stale and moving picture.
base: [moving_target, misaligned, latency, dropout]
