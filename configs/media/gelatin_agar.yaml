# Gelatin + agar mixture (tissue-mimicking material of Madsen et al., Ultrasound Med Biol 31(1),
# 2005: "Tissue-mimicking agar/gelatin materials for use in heterogeneous elastography
# phantoms"), whose storage moduli span about 20-100 kPa by agar fraction; a mid value here.
medium: gelatin_agar
tissue:
  material: elastic
  youngs_modulus_kpa: 45.0
  poisson_ratio: 0.45
  density_kg_m3: 1045.0
needle:
  puncture_force_n: 1.2
  friction_n_per_mm: 0.01
  cutting_force_n: 0.6
  surface_stiffness_n_mm: 0.4
  # Bevel-tip deflection (Webster et al., IJRR 2006): how the radius is chosen and bounded by
  # the task is in gelatin.yaml (stiff end of the 500-800 mm band, R >= 750 mm).
  # R = 775 mm: between gelatin and agar (stiffer gels bend more).
  bevel_curvature_per_m: 1.29
# Ultrasound appearance: Madsen et al. 2005 agar/gelatin TMM with glass-bead scatterers: the
# densest, most echogenic speckle of the five, attenuation about 0.5-0.7 dB/cm/MHz; the lowest
# needle contrast.
ultrasound:
  scatterer_density_per_mm2: 80.0
  echogenicity_db: 2.0
  attenuation_db_cm_mhz: 0.6
  lesion_radius_mm: 3.0
  lesion_echogenicity_db: -6.0
  needle_echo_db: 29.0
  reverb_count_n: 2
  reverb_decay_db: 10.0
  shadow_db: 5.0
