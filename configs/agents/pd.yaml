# PD baseline gains per control mode (agents/pd.py). `limit` is the env's full-scale action:
# needle.max_speed_mm_s (velocity) or needle.max_force_n (force).
velocity:
  kp: 2.0      # (mm/s) per mm of along-axis error: a 0.5 s time constant
  kd: 0.0      # the acceleration limit already smooths the motion
  limit: 10.0
force:
  # The axis behaves like v = (F - R) / (b + kd) with drive damping b = 0.1 N/(mm/s) and
  # resistance R (friction + cutting, about 0.7 N in gelatin): kp sets the resting error R/kp
  # (under 0.5 mm), kd slows the loop to (b + kd)/kp = 0.2 s so that one frame of latency and a
  # 50 ms step keep it stable.
  kp: 1.5      # N per mm
  kd: 0.2      # N per mm/s, on the measured tip speed
  limit: 5.0
