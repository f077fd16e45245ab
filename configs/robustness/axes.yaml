# Perturbation axes of `needle-gym robustness` (needle_gym/benchmark/robustness.py).
#
# Each axis is one named knob with levels from mild to failure. A level is a value (what the
# plots and the tables show, in the axis's unit) and the config overrides that make it, merged
# over the scenario (`scenario`, default: default) and the axis's own `overrides` (common to
# all its levels). The first level is the mild end (today's default where there is one).
# `imaging: true` marks the axes that act on the frame only (the oracle sees no frame: it must
# not break on them before an image-based localizer does).
version: 1
scenario: default
axes:
  speckle:
    summary: background speckle raised against the needle (echogenicity and noise floor)
    unit: dB
    imaging: true
    levels:
      - {value: 0, overrides: {}}
      - {value: 6, overrides: {ultrasound: {echogenicity_db: 6.0, noise_floor_db: -24.0}}}
      - {value: 12, overrides: {ultrasound: {echogenicity_db: 12.0, noise_floor_db: -18.0}}}
      - {value: 16, overrides: {ultrasound: {echogenicity_db: 16.0, noise_floor_db: -14.0}}}
      - {value: 20, overrides: {ultrasound: {echogenicity_db: 20.0, noise_floor_db: -10.0}}}
      - {value: 30, overrides: {ultrasound: {echogenicity_db: 30.0, noise_floor_db: 0.0}}}
  gain:
    summary: gain up and dynamic range down together, until the display saturates
    unit: dB gain
    imaging: true
    levels:
      - {value: 28, overrides: {}}
      - {value: 36, overrides: {ultrasound: {gain_db: 36.0, dynamic_range_db: 60.0}}}
      - {value: 42, overrides: {ultrasound: {gain_db: 42.0, dynamic_range_db: 52.0}}}
      - {value: 45, overrides: {ultrasound: {gain_db: 45.0, dynamic_range_db: 48.0}}}
      - {value: 48, overrides: {ultrasound: {gain_db: 48.0, dynamic_range_db: 45.0}}}
      - {value: 54, overrides: {ultrasound: {gain_db: 54.0, dynamic_range_db: 40.0}}}
  needle_echo:
    summary: the shaft's echo at normal incidence (a thinner, rougher or coated needle)
    unit: dB
    imaging: true
    levels:
      - {value: 30, overrides: {}}
      - {value: 27, overrides: {ultrasound: {needle_echo_db: 27.0}}}
      - {value: 24, overrides: {ultrasound: {needle_echo_db: 24.0}}}
      - {value: 21, overrides: {ultrasound: {needle_echo_db: 21.0}}}
      - {value: 18, overrides: {ultrasound: {needle_echo_db: 18.0}}}
      - {value: 10, overrides: {ultrasound: {needle_echo_db: 10.0}}}
  insertion_angle:
    summary: steeper insertion, the shaft turning away from the beam (Nichols et al. 2003)
    unit: deg
    imaging: true
    overrides: {env: {target_depth_range_mm: [15.0, 25.0]}}
    levels:
      - {value: 30, overrides: {env: {insertion_angle_range_deg: [30.0, 30.0]}}}
      - {value: 50, overrides: {env: {insertion_angle_range_deg: [50.0, 50.0]}}}
      - {value: 65, overrides: {env: {insertion_angle_range_deg: [65.0, 65.0]}}}
      - {value: 75, overrides: {env: {insertion_angle_range_deg: [75.0, 75.0]}}}
      - {value: 80, overrides: {env: {insertion_angle_range_deg: [80.0, 80.0]}}}
      - {value: 85, overrides: {env: {insertion_angle_range_deg: [85.0, 85.0]}}}
  out_of_plane:
    summary: frequent long misalignment events, their offset (mm) and tilt growing together
    unit: mm offset
    imaging: true
    overrides: {out_of_plane: {event_rate_per_s: 0.3, duration_range_s: [2.0, 5.0]}}
    levels:
      - {value: 0.25, overrides: {out_of_plane: {offset_range_mm: [0.25, 0.25], tilt_range_deg: [1.0, 1.0]}}}
      - {value: 0.5, overrides: {out_of_plane: {offset_range_mm: [0.5, 0.5], tilt_range_deg: [2.0, 2.0]}}}
      - {value: 0.75, overrides: {out_of_plane: {offset_range_mm: [0.75, 0.75], tilt_range_deg: [3.0, 3.0]}}}
      - {value: 1.0, overrides: {out_of_plane: {offset_range_mm: [1.0, 1.0], tilt_range_deg: [4.0, 4.0]}}}
      - {value: 1.5, overrides: {out_of_plane: {offset_range_mm: [1.5, 1.5], tilt_range_deg: [5.0, 5.0]}}}
      - {value: 2.5, overrides: {out_of_plane: {offset_range_mm: [2.5, 2.5], tilt_range_deg: [6.0, 6.0]}}}
  slice_thickness:
    summary: the elevation beam's thickness under the misaligned scenario's events
    unit: mm
    imaging: true
    overrides:
      out_of_plane: {event_rate_per_s: 0.3, duration_range_s: [2.0, 5.0],
                     offset_range_mm: [0.3, 1.2], tilt_range_deg: [2.0, 6.0]}
    levels:
      - {value: 3.0, overrides: {ultrasound: {slice_thickness_mm: 3.0}}}
      - {value: 2.0, overrides: {ultrasound: {slice_thickness_mm: 2.0}}}
      - {value: 1.5, overrides: {ultrasound: {slice_thickness_mm: 1.5}}}
      - {value: 1.0, overrides: {ultrasound: {slice_thickness_mm: 1.0}}}
      - {value: 0.6, overrides: {ultrasound: {slice_thickness_mm: 0.6}}}
      - {value: 0.3, overrides: {ultrasound: {slice_thickness_mm: 0.3}}}
  reverberation:
    summary: more and stronger reverberation copies of the shaft below it
    unit: dB decay
    imaging: true
    levels:
      - {value: 6, overrides: {}}
      - {value: 3, overrides: {ultrasound: {reverb_count_n: 8, reverb_decay_db: 3.0}}}
      - {value: 1.5, overrides: {ultrasound: {reverb_count_n: 12, reverb_decay_db: 1.5}}}
      - {value: 0.5, overrides: {ultrasound: {reverb_count_n: 20, reverb_decay_db: 0.5}}}
      - {value: 0.2, overrides: {ultrasound: {reverb_count_n: 20, reverb_decay_db: 0.2}}}
      - {value: 0, overrides: {ultrasound: {reverb_count_n: 20, reverb_decay_db: 0.0}}}
  shadow:
    summary: echo lost beneath the shaft (acoustic shadow)
    unit: dB
    imaging: true
    levels:
      - {value: 4, overrides: {}}
      - {value: 10, overrides: {ultrasound: {shadow_db: 10.0}}}
      - {value: 20, overrides: {ultrasound: {shadow_db: 20.0}}}
      - {value: 30, overrides: {ultrasound: {shadow_db: 30.0}}}
      - {value: 45, overrides: {ultrasound: {shadow_db: 45.0}}}
      - {value: 60, overrides: {ultrasound: {shadow_db: 60.0}}}
  tissue_motion:
    summary: respiration-like motion of the tissue, [lateral, axial] amplitude scaled (axial shown)
    unit: mm axial
    levels:
      - {value: 0, overrides: {}}
      - {value: 0.5, overrides: {tissue_motion: {amplitude_mm: [0.17, 0.5]}}}
      - {value: 1, overrides: {tissue_motion: {amplitude_mm: [0.33, 1.0]}}}
      - {value: 1.5, overrides: {tissue_motion: {amplitude_mm: [0.5, 1.5]}}}
      - {value: 2, overrides: {tissue_motion: {amplitude_mm: [0.67, 2.0]}}}
      - {value: 3, overrides: {tissue_motion: {amplitude_mm: [1.0, 3.0]}}}
  dropped_frames:
    summary: frames lost by the scanner's stream (the trackers predict through the gaps)
    unit: probability
    levels:
      - {value: 0.0, overrides: {}}
      - {value: 0.3, overrides: {env: {frame_drop_prob: 0.3}}}
      - {value: 0.6, overrides: {env: {frame_drop_prob: 0.6}}}
      - {value: 0.8, overrides: {env: {frame_drop_prob: 0.8}}}
      - {value: 0.9, overrides: {env: {frame_drop_prob: 0.9}}}
      - {value: 0.95, overrides: {env: {frame_drop_prob: 0.95}}}
  latency:
    summary: frames between capture and observation (50 ms each)
    unit: frames
    levels:
      - {value: 1, overrides: {}}
      - {value: 2, overrides: {env: {latency_frames: 2}}}
      - {value: 4, overrides: {env: {latency_frames: 4}}}
      - {value: 6, overrides: {env: {latency_frames: 6}}}
      - {value: 8, overrides: {env: {latency_frames: 8}}}
      - {value: 12, overrides: {env: {latency_frames: 12}}}
  false_detections:
    summary: tip detections replaced by outliers 2-10 mm from the tip, at this rate
    unit: probability
    levels:
      - {value: 0.0, overrides: {}}
      - {value: 0.05, overrides: {env: {false_detection_prob: 0.05}}}
      - {value: 0.1, overrides: {env: {false_detection_prob: 0.1}}}
      - {value: 0.2, overrides: {env: {false_detection_prob: 0.2}}}
      - {value: 0.4, overrides: {env: {false_detection_prob: 0.4}}}
      - {value: 0.6, overrides: {env: {false_detection_prob: 0.6}}}
