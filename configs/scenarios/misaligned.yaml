name: misaligned
version: 1
episodes: 100
summary: >-
  Frequent, long out-of-plane events: the needle leaves the image plane by millimetres for
  seconds, the localizer sees only where it crosses the plane (or nothing), and the tracker must
  bridge the gap on the encoder.
base: [default]
overrides:
  out_of_plane:
    event_rate_per_s: 0.4
    duration_range_s: [1.5, 4.0]
    offset_range_mm: [2.0, 5.0]
    tilt_range_deg: [1.0, 4.0]
