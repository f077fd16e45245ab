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
