# Distilled water at 25 C: no elastic tissue. The needle moves with viscous drag only; no
# puncture, no cutting, nothing deforms. Viscosity 0.89 mPa s (CRC Handbook); for a 22 G shaft
# the skin-friction drag per inserted mm is of order 1e-5 N per mm/s, kept small here.
medium: water
tissue:
  material: fluid
needle:
  puncture_force_n: 0.0
  friction_n_per_mm: 0.0
  cutting_force_n: 0.0
  surface_stiffness_n_mm: 0.0
  fluid_drag_n_s_per_mm2: 0.00001
