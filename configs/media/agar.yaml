# Agar phantom (about 2-3 % w/w agar).
# Young's modulus: 1-3 % agar gels measure roughly 30-200 kPa, stiffer and more brittle than
# gelatin (Manickam, Machireddy and Seshadri, J Mech Behav Biomed Mater 35, 2014; Souza et al.,
# Phys Med Biol 61, 2016). Brittle gels puncture at a higher force and cut more.
medium: agar
tissue:
  material: elastic
  youngs_modulus_kpa: 80.0
  poisson_ratio: 0.45
  density_kg_m3: 1030.0
needle:
  puncture_force_n: 1.5
  friction_n_per_mm: 0.012
  cutting_force_n: 0.8
  surface_stiffness_n_mm: 0.6
  # Bevel-tip deflection (Webster et al., IJRR 2006): how the radius is chosen and bounded by
  # the task is in gelatin.yaml (stiff end of the 500-800 mm band, R >= 750 mm).
  # R = 750 mm: the stiffest, toughest gel here bends the most; the radius falls as the
  # medium's stiffness and toughness rise (Misra et al., IJRR 29(13), 2010).
  bevel_curvature_per_m: 1.33
# Ultrasound appearance: agar tissue-mimicking material with scatterers; denser, brighter speckle
# and about 0.5 dB/cm/MHz (Madsen et al., Ultrasound Med Biol 24, 1998; Culjat et al. 2010), so
# the needle stands out less than in gelatin.
ultrasound:
  scatterer_density_per_mm2: 60.0
  echogenicity_db: 0.0
  attenuation_db_cm_mhz: 0.5
  lesion_radius_mm: 3.0
  lesion_echogenicity_db: -6.0
  needle_echo_db: 30.0
  reverb_count_n: 3
  reverb_decay_db: 9.0
  shadow_db: 5.0
