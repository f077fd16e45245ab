# Gelatin phantom (about 10 % w/w gelatin in water).
# Young's modulus: 10 % gelatin gels measure roughly 10-30 kPa in indentation and elastography
# (Hall, Bilgen, Insana and Krouskop, IEEE TUFFC 44(6), 1997). Near-incompressible; 0.45 keeps
# constant-strain triangles free of volumetric locking while staying close.
# Needle forces for 20-22 G needles in soft gelatin: puncture about 0.5-1 N, shaft friction about
# 0.005-0.015 N/mm (Gerwen, Dankelman and van den Dobbelsteen, Med Eng Phys 34, 2012, review).
medium: gelatin
tissue:
  material: elastic
  youngs_modulus_kpa: 20.0
  poisson_ratio: 0.45
  density_kg_m3: 1050.0
needle:
  puncture_force_n: 0.8
  friction_n_per_mm: 0.008
  cutting_force_n: 0.4
  surface_stiffness_n_mm: 0.25
