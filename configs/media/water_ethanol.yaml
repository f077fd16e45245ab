# Distilled water + ethanol (about 10 % v/v, which matches the 1540 m/s of soft tissue at 25 C;
# Martin and Spinks, Ultrasound Med Biol 27, 2001). A fluid: drag only, nothing deforms.
# Viscosity of a 10 % ethanol solution about 1.3 mPa s (CRC Handbook).
medium: water_ethanol
tissue:
  material: fluid
needle:
  puncture_force_n: 0.0
  friction_n_per_mm: 0.0
  cutting_force_n: 0.0
  surface_stiffness_n_mm: 0.0
  fluid_drag_n_s_per_mm2: 0.000015
