name: misaligned
version: 1
episodes: 100
summary: >-
  Frequent, long out-of-plane events with the needle tilted through the image plane: the
  localizer takes the point where the shaft crosses the plane for the tip (the paper's
  misalignment), short of the true tip, and a controller that trusts it pushes on and
  overshoots.
base: [default]
overrides:
  out_of_plane:
    event_rate_per_s: 0.3
    duration_range_s: [2.0, 5.0]
    offset_range_mm: [0.3, 1.2]
    tilt_range_deg: [2.0, 6.0]
