# needle_gym defaults. Mirrors the dataclass defaults in needle_gym/config.py (a test keeps them
# equal). Units are in the key names. A medium preset (configs/media/) merges on top.
medium: gelatin
dt_s: 0.05                      # the paper's simulation step

geometry:
  image_width_px: 640           # GE LOGIQ P5 frames in the paper
  image_height_px: 480
  pixel_mm: 0.08
  insertion_angle_deg: 30.0
  entry_mm: [4.0, 4.0]          # where the needle meets the tissue surface
  target_mm: [25.65, 16.5]      # 25 mm along the 30 deg axis from the entry
  needle_roi_width_mm: 6.0      # the tissue mesh is twice as wide (paper, Fig. 3)
  roi_margin_mm: 10.0

tissue:
  material: elastic             # elastic | fluid (water: drag only, nothing deforms)
  youngs_modulus_kpa: 30.0
  poisson_ratio: 0.45
  density_kg_m3: 1050.0
  thickness_mm: 10.0
  rayleigh_alpha_per_s: 2.0
  rayleigh_beta_s: 0.005
  nodes_along: 11               # 11 x 24 as in Fig. 3; 7 x 7 as in Fig. 5 also works
  nodes_across: 24
  plane: strain                 # strain (thick block) | stress (thin slab of thickness_mm)
  boundary: fixed_far_and_sides # every edge but the entry surface is fixed
  max_force_n: 8.0

needle:
  diameter_mm: 0.718            # 22 G
  length_mm: 100.0
  carriage_mass_kg: 0.5
  axis_friction_n: 0.1
  max_speed_mm_s: 10.0
  max_accel_mm_s2: 100.0
  max_force_n: 5.0
  surface_stiffness_n_mm: 0.3
  puncture_force_n: 1.0
  friction_n_per_mm: 0.01
  cutting_force_n: 0.5
  fluid_drag_n_s_per_mm2: 0.0001

out_of_plane:
  event_rate_per_s: 0.05
  duration_range_s: [0.5, 2.0]
  offset_range_mm: [1.0, 4.0]
  tilt_range_deg: [0.5, 3.0]
  ramp_s: 0.2

ultrasound:
  center_frequency_mhz: 10.0

localizer:
  mode: fast

tracker:
  gate_chi2: 13.8
