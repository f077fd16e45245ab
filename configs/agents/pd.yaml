# PD baseline gains per control mode (agents/pd.py). `limit` is the env's full-scale action:
# needle.max_speed_mm_s (velocity) or needle.max_force_n (force).
velocity:
  kp: 2.0      # (mm/s) per mm of along-axis error: a 0.5 s time constant
  kd: 0.0      # the acceleration limit already smooths the motion
  limit: 10.0
force:
  kp: 0.5      # N per mm
  kd: 0.05     # N per mm/s, on the measured tip speed
  limit: 5.0
