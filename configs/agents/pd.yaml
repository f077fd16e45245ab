# PD baseline gains per control mode (agents/pd.py). `limit` is the env's full-scale action:
# needle.max_speed_mm_s (velocity) or needle.max_force_n (force).
velocity:
  kp: 2.0      # (mm/s) per mm of along-axis error: a 0.5 s time constant
  kd: 0.0      # the acceleration limit already smooths the motion
  limit: 10.0
force:
  # The carriage is light (0.5 kg) and the drive's damping b = 0.1 N/(mm/s) is all that slows
  # it: a force F drives it at about (F - R) / b within one 50 ms step (R: friction and cutting).
  # So the loop is discrete: the error shrinks by kp * dt / b per step (0.5 at kp = 1), and a
  # derivative term acts on a speed one step old, which with kd > b flips sign every step (a
  # limit cycle at full speed: the needle never rests, measured with the at-rest success). The
  # axis's Coulomb friction (0.1 N) holds the needle once kp * error falls below it.
  kp: 1.0      # N per mm
  kd: 0.0      # N per mm/s
  limit: 5.0
