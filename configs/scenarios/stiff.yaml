name: stiff
version: 1
episodes: 100
summary: >-
  Stiff, tough tissue: the surface indents under a large puncture force, then gives way and the
  tip jumps forward as the stored deformation is released, at a speed the controller did not
  command.
overrides:
  medium: agar
  tissue: {youngs_modulus_kpa: 150.0}
  needle: {puncture_force_n: 3.0, surface_stiffness_n_mm: 1.0, cutting_force_n: 1.2}
