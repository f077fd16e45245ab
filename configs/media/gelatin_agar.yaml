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
