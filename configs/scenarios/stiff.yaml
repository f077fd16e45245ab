name: stiff
version: 1
episodes: 100
summary: >-
  Stiff, tough tissue under force control: the surface holds until a 2 N puncture and the tip
  then cuts against 1 N, so a force command that shrinks with the remaining distance falls into
  the dead zone of cutting and static friction and the needle stalls short of the target, while
  pushing harder makes it jump on once the tissue gives way.
overrides:
  medium: agar
  env: {control_mode: force}
  tissue: {youngs_modulus_kpa: 120.0}
  needle: {puncture_force_n: 2.0, surface_stiffness_n_mm: 0.8, cutting_force_n: 1.0}
