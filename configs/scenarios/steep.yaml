name: steep
version: 1
episodes: 100
summary: >-
  Steep insertion angles (45-60 deg): the shaft turns away from the beam, its specular echo
  falls steeply (Nichols et al. 2003), and the localizer loses the needle in the speckle.
base: [default]
overrides:
  env: {insertion_angle_range_deg: [45.0, 60.0], target_depth_range_mm: [15.0, 25.0]}
