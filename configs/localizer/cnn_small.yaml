# A faster variant of cnn.yaml to try against the speed goal (<= 4 ms a 640 x 480 frame on one
# core): narrower networks, whose inference is about half the shipped ones' (the first network
# widths 8, 16, 32: ~31,000 parameters), and two more epochs in the time the narrower network
# saves. Whole sections replace the base's. Train it with
#   needle-gym train-localizer --config configs/localizer/cnn_small.yaml --weights W.pt --json
# and compare on tune before it may replace the shipped weights (cnn.yaml must then say this).
base: cnn.yaml
network:
  input_wh: [160, 120]
  channels: [8, 16, 32]
refiner:
  crop_px: 48
  mm_per_px: 0.1
  channels: [8, 12]
  jitter_mm: 0.35
  jitter_deg: 2.0
  epochs: 4
  batch: 128
  lr: 0.003
budget:
  frames: 14000
  val_frames: 800
  epochs: 10
  batch: 64
  lr: 0.003
  weight_decay: 0.0001
  threads: 2
  workers: 2
