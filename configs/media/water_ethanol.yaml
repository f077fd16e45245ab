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
  bevel_curvature_per_m: 0.0       # a fluid has no tissue to push the bevel: straight
# Ultrasound appearance: nearly anechoic; a few specks (micro-bubbles and impurities left by
# mixing) at a density far too low for speckle. 1540 m/s (see above); attenuation close to
# water's (Duck 1990). A very bright needle with strong reverberation, slightly less than water.
ultrasound:
  speed_of_sound_m_s: 1540.0
  scatterer_density_per_mm2: 0.5
  echogenicity_db: -12.0
  attenuation_db_cm_mhz: 0.03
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
  needle_echo_db: 38.0
  reverb_count_n: 6
  reverb_decay_db: 4.0
  shadow_db: 0.0
