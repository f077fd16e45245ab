name: latency
version: 1
episodes: 100
summary: >-
  2-4 frames (100-200 ms) between capture and observation: the agent acts on where the tip
  was, and a controller tuned for one frame overshoots.
base: [default]
overrides:
  env: {latency_frames: 2, latency_spread_frames: 2}
