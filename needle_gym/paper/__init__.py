"""The paper's reproduction (*Real-time Needle Tip Localization in 2D Ultrasound Images for
Robotic Biopsies*): what it measured, measured here the same way.

- Table I, the localizer's step times and their bin packing (:mod:`.table1`:
  :func:`measure_mode`, :func:`timing_report`);
- the Kalman tracking study on the paper's protocol, Q and R tuned, held-out RMS per run
  (:mod:`.protocol`, :mod:`.kalman_study`: :func:`paper_tracking_study`), and the env's grid
  study (:mod:`.tracking_grid`);
- the localizer's accuracy on rendered frames (:mod:`.localizer_accuracy`,
  :mod:`.scanner_look_accuracy`, :mod:`.tip_sweep`) and the target detector's
  (:mod:`.target_accuracy`);
- one insertion and retraction, the paper's simulation (:mod:`.insertion`: :func:`simulate`).

With the noise model (``sensing="oracle"``) the tracking study adds the paper's bench error to the
truth and tunes the filter against the truth: that the filter beats the raw measurements there
holds by construction. The image-fed study (``sensing="image"``) is the measurement.
"""

from __future__ import annotations

from needle_gym.paper.insertion import simulate
from needle_gym.paper.kalman_study import paper_tracking_study
from needle_gym.paper.localizer_accuracy import evaluate as evaluate_localizer
from needle_gym.paper.table1 import measure_mode, timing_report
from needle_gym.paper.target_accuracy import evaluate_target
from needle_gym.paper.tracking_grid import tracking_study

__all__ = [
    "evaluate_localizer",
    "evaluate_target",
    "measure_mode",
    "paper_tracking_study",
    "simulate",
    "timing_report",
    "tracking_study",
]
