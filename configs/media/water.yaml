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
  bevel_curvature_per_m: 0.0       # a fluid has no tissue to push the bevel: straight
# Ultrasound appearance: anechoic (no scatterers; the target is a bead, below). Sound speed
# 1497 m/s at 25 C; attenuation 0.0022 dB/cm/MHz^2 (Duck, Physical Properties of Tissue, 1990), i.e. about
# 0.02 dB/cm/MHz at 10 MHz. Against black, the needle is very bright and rings strongly (the
# comet tail is strongest in water: Huang et al., J Ultrasound Med 26, 2007); no shadow to see.
ultrasound:
  speed_of_sound_m_s: 1497.0
  scatterer_density_per_mm2: 0.0
  echogenicity_db: -60.0
  attenuation_db_cm_mhz: 0.02
  # The target: no tissue to hold a hypoechoic lesion, so, as a water-tank phantom holds its
  # target, a bead of scattering gel (agar with a graphite or glass-bead scatterer, as in
  # tissue-mimicking inclusions: Madsen et al., Ultrasound Med Biol 31(1), 2005; Culjat et al.
  # 2010) suspended at the target: a disk of lesion_radius_mm (the env draws it) filled with
  # fully developed speckle 6 dB below 0 dB tissue: still about 24 dB above the black fluid,
  # and dim enough beside the 40 dB needle that the needle localizer does not take the bead
  # for the shaft (at +6 dB PD's success in water fell to about half). Its scatterers move
  # like the others (a fluid does not deform: they stay put).
  lesion_radius_mm: 3.0
  bead_density_per_mm2: 50.0
  bead_echogenicity_db: -6.0
  needle_echo_db: 40.0
  reverb_count_n: 8
  reverb_decay_db: 6.0             # 9 lines fading: the deep ones are gone
  shadow_db: 0.0
