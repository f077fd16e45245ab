# The CNN localizer's training (needle-gym train-localizer): every range its frames are drawn
# from, the network's size, the budget and the seeds. Ranges are [low, high], drawn uniformly
# (insert_mm log-uniformly); fractions are of all frames. The robustness sweep's imaging axes
# go past several of these ranges on purpose (speckle above 12 dB, gain above 40 dB, needle
# echo below 18 dB, insertion angles above 70 deg, shadow above 20 dB, slice thickness below
# 0.8 mm): there the network is judged outside what it was trained on. Its reverberation axis
# (up to 20 copies, down to 0 dB decay) lies inside the reverb ranges below.
version: 1
seeds:
  train_block: 0        # frames i = 0..frames-1 reset with seeds.split_seed("train", block, i)
  val_block: 0          # validation frames from the tune split's block
  torch_seed: 0         # the network's initial weights, the batch order and the augmentation
network:
  input_wh: [160, 120]  # the scan area is letterboxed into this (aspect kept)
  channels: [16, 24, 40]
  maps_stride: 4        # the heat maps at a quarter of the input (the refiner reads the tip)
  resize: pyramid       # the scan area shrunk by cv2.pyrDown, then one exact bilinear warp
# the second network, the refiner: the tip read at full resolution in a crop about the first
# network's tip, trained after it on crops about the true tip
refiner:
  crop_px: 32           # the crop's side (px) ...
  mm_per_px: 0.1        # ... at this scale: 3.2 mm, turned so that the shaft points along +x
  channels: [12, 16]
  jitter_mm: 0.5        # the crop's centre off the true tip (std per axis; the first network's
  jitter_deg: 2.0       # tip errs by 0.3-0.5 mm) and its axis off the shaft's (std)
  epochs: 4
  batch: 128
  lr: 0.003
budget:                 # about 12 minutes on 2 cores (rendering on both, then both networks)
  frames: 14000
  val_frames: 800
  epochs: 10
  batch: 64
  lr: 0.003
  weight_decay: 0.0001
  threads: 2            # torch.set_num_threads while training (inference: 1)
  workers: 2            # processes rendering frames (one thread each)
data:
  media: [water, water_ethanol, gelatin, agar, gelatin_agar]
  kinds: {none: 0.2, misaligned: 0.15, out_of_plane: 0.05}   # the rest in plane
  angle_deg: [3.0, 70.0]        # from the horizontal; left or right entry alike
  up_fraction: 0.25             # needles entering deep at the side, going up
  insert_mm: [1.5, 45.0]        # shaft inside the frame (short ones common: log-uniform)
  entry_x_mm: [-3.0, 8.0]       # entry from the side edge (negative: outside the frame)
  entry_y_mm: [0.3, 6.0]        # entry depth of needles going down
  tip_margin_mm: 1.5            # tips stay this far inside the rendered frame
  misaligned_tip_z_mm: [0.5, 3.0]    # the tip's elevation when the shaft leaves the plane
  out_of_plane_z_mm: [1.5, 4.0]      # the whole shaft this far off the plane (nothing shows)
  pixel_mm: [0.06, 0.11]        # the renderer's pixel size (640 x 480 px: 38-70 mm wide)
  compound_fraction: 0.25       # frames the mean of 3 renders (spatial compounding)
  ultrasound:                   # renderer settings, in place of the medium preset's
    gain_db: [20.0, 40.0]
    dynamic_range_db: [50.0, 80.0]
    noise_floor_db: [-36.0, -18.0]
    center_frequency_mhz: [7.0, 13.0]
    focus_depth_mm: [10.0, 35.0]
    slice_thickness_mm: [0.8, 3.0]
    tip_echo_db: [0.0, 10.0]
    reverb_count_n: [0, 20]
    reverb_decay_db: [0.0, 10.0]
    shadow_db: [0.0, 20.0]
    tgc_compensation_frac: [0.5, 1.0]
  medium_offsets:               # added to the medium preset's own (a fluid stays black)
    echogenicity_db: [-3.0, 12.0]
    needle_echo_db: [-12.0, 4.0]
  medium_scales:                # times the medium preset's own
    scatterer_density_per_mm2: [0.4, 1.4]
  look_fraction: 0.75           # frames through a random scanner display chain
  look_pixel_mm: [0.05, 0.15]   # its output pixel size (the chain's other ranges:
                                # needle_gym.imaging.scanner_look.random_look)
  zoom_fraction: 0.3            # frames cut to part of the field of view
  zoom_size: [0.5, 0.95]        # the part kept, per side
  distractors:                  # bright interfaces and tissue boundaries
    fraction: 0.5               # frames with any
    count: [1, 3]
    near_needle_fraction: 0.35  # of them at the needle's angle (within 8 deg)
    level_db: [8.0, 25.0]       # their echo over the background
    thickness_mm: [0.3, 1.0]
    length_mm: [30.0, 100.0]     # most span the field of view, as layers do
    curvature_per_mm: [-0.01, 0.01]
    boundary_fraction: 0.3      # of them a step in echogenicity instead of a line
    boundary_db: [-8.0, 8.0]
  targets:                      # the target as the env draws it, mostly on the needle's line
    ahead_fraction: 0.6         # of frames with a needle: the target ahead of its tip
    gap_mm: [-4.0, 15.0]        # tip to the disk's near edge (negative: inside, to its centre)
    across_mm: [-1.5, 1.5]      # the disk's centre off the needle's line
    radius_mm: [1.5, 4.5]       # the env: 2-4 mm
    lesion_echogenicity_db: [-12.0, 3.0]   # tissue (the env: -6 dB)
    bead_echogenicity_db: [0.0, 12.0]      # fluids' bead (the env: 6 dB)
