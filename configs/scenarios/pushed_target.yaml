name: pushed_target
version: 1
episodes: 100
summary: >-
  Soft tissue that the needle drags: shaft friction and cutting load a soft block, the embedded
  target moves ahead of the tip while the needle advances and springs back when it stops, so a
  controller that chases the seen target keeps pushing it away, then overshoots it.
base: [default]
overrides:
  env: {randomize_medium: false}
  medium: gelatin
  tissue:
    # soft breast tissue: fat and fibroglandular tissue about 3-5 kPa (Samani et al. 2007); the
    # target's displacement under insertion a few millimetres (DiMaio and Salcudean 2003)
    youngs_modulus_kpa: 5.0
  needle:
    friction_n_per_mm: 0.03
    cutting_force_n: 0.8
