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
  # Bevel-tip deflection: a constant-curvature arc toward the bevel (Webster et al., IJRR 25(5),
  # 2006). Published radii: tens of mm for flexible nitinol or articulated tips, 500-800 mm for
  # stiffer needles in phantoms; a 22 G stainless needle in gel sits at that stiff end, about
  # 1 mm of drift over a few cm (issue 12). Drift at depth s is (1 - cos(s/R)) R ~ s^2 / (2 R).
  # Bounded by the task: targets 15-28 mm deep, up to 0.4 mm off the axis, 1 mm tolerance; the
  # worst case (bevel away from the target's side) misses by 0.4 + s^2 / (2 R) and must stay
  # under 1 mm with room for the image's error, so R >= 750 mm here (drift(28) <= 0.52 mm).
  # R = 800 mm: the softest gel, the stiff end of the band; 1 mm at 40 mm.
  bevel_curvature_per_m: 1.25
# Ultrasound appearance: gelatin phantoms with a scatterer additive (flour, cellulose or
# graphite) give fully developed but moderately dark speckle; attenuation about 0.1-0.5
# dB/cm/MHz by additive (Culjat et al., "A review of tissue substitutes for ultrasound
# imaging", Ultrasound Med Biol 36(6), 2010). The paper's target region is a hypoechoic circle.
ultrasound:
  scatterer_density_per_mm2: 50.0
  echogenicity_db: -2.0
  attenuation_db_cm_mhz: 0.3
  lesion_radius_mm: 3.0
  lesion_echogenicity_db: -6.0
  needle_echo_db: 32.0
  reverb_count_n: 3
  reverb_decay_db: 8.0
  shadow_db: 4.0
