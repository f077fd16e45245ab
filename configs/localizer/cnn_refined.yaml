# The CNN localizer with its second network, the refiner (needle_gym.localization.cnn:
# build_refiner): the tip read at the frame's full resolution in a crop about the first
# network's tip. Everything but the refiner section is configs/localizer/cnn.yaml's, which the
# shipped weights were trained from; `needle-gym train-localizer --config
# configs/localizer/cnn_refined.yaml` trains both networks.
base: cnn.yaml
refiner:
  crop_px: 48           # the crop's side (px) ...
  mm_per_px: 0.1        # ... at this scale: 4.8 mm, turned so that the shaft points along +x
  channels: [12, 16]
  jitter_mm: 0.35       # the crop's centre off the true tip (std per axis; the first network's
  jitter_deg: 2.0       # tip errs by 0.2-0.5 mm) and its axis off the shaft's (std)
  epochs: 4
  batch: 128
  lr: 0.003
