"""The info dict of NeedleInsert-v0: every key, its unit and its meaning.

The truth lives here, never in the observation. The env card's table is made from
:data:`INFO_FIELDS` and a test checks the env's infos against it, key for key.
"""

from __future__ import annotations

from dataclasses import dataclass

from needle_gym.io import rst_table


@dataclass(frozen=True)
class InfoField:
    """One key of the info dict."""

    name: str
    unit: str
    meaning: str
    when: str = "always"  # "always", "reset" (reset's info only), "step", or "opt-in"


INFO_FIELDS: tuple[InfoField, ...] = (
    InfoField("time_s", "s", "simulated time since reset"),
    InfoField("true_tip_mm", "mm (2,)", "the true needle tip, image frame (x right, y down)"),
    InfoField("true_target_mm", "mm (2,)", "the true target, moving with the tissue"),
    InfoField("target_shift_mm", "mm", "how far the tissue has carried the target from rest"),
    InfoField("target_distance_mm", "mm", "true tip to true target: what the task judges"),
    InfoField("localizer", "dict", "this frame's raw localizer output: detected, tip_mm, "
              "angle_deg, confidence, reason (why not detected)"),
    InfoField("visible", "dict", "what the frame shows of the shaft: tip_mm (its deepest "
              "visible point: the tip in plane, the plane crossing when misaligned; None when "
              "none shows), length_mm, reaches_tip"),
    InfoField("target_detector", "dict", "this frame's raw target detection: detected, "
              "centre_mm (None when not detected), covered (the needle as known lay on the "
              "tracked target: not detected by rule)"),
    InfoField("kalman_tip_mm", "mm (2,)", "the Kalman tracker's tip estimate (current frame)"),
    InfoField("tip_estimate_error_mm", "mm", "Kalman tip estimate to true tip (in the image "
              "frame): the sensing error"),
    InfoField("probe_offset_mm", "mm (2,)", "the probe's displacement: image = world - offset "
              "(world: the image frame at reset; the truth above is in it)"),
    InfoField("detected", "bool", "the localizer found the needle in this frame"),
    InfoField("tip_gated", "bool", "the Kalman gate rejected this frame's tip measurement "
              "(tracker.mode gated)"),
    InfoField("misaligned", "bool", "the needle is out of the image plane in this frame"),
    InfoField("forces_n", "N (dict)", "needle-tissue forces of the step: applied_n, "
              "stiffness_n, friction_n, cutting_n, damping_n, drag_n, ..."),
    InfoField("depth_mm", "mm", "insertion depth (the robot's encoder)"),
    InfoField("speed_mm_s", "mm/s", "insertion speed (the robot's encoder)"),
    InfoField("at_rest", "bool", "the needle is slower than env.rest_speed_mm_s"),
    InfoField("phase", "str", "insert, or retract (insert_retract task, after the dwell)"),
    InfoField("is_success", "bool", "the task succeeded (the tip held at rest on the target)"),
    InfoField("failure", "str or None", "force_limit, overshoot or left_roi; None otherwise"),
    InfoField("params", "dict", "the episode's drawn parameters (EpisodeParams)", "reset"),
    InfoField("reward_terms", "dict", "the reward's terms; they add up to the reward", "step"),
    InfoField("stage_ms", "ms (dict)", "wall time per stage: physics, render, localize, "
              "track, target (env.info_stage_ms)", "opt-in"),
)  # fmt: skip

INFO_NAMES = tuple(f.name for f in INFO_FIELDS)


def expected_keys(when: str, *, stage_ms: bool = False) -> set[str]:
    """The keys of a ``reset`` or ``step`` info (with ``stage_ms`` when it is switched on)."""
    keep = {"always", when} | ({"opt-in"} if stage_ms else set())
    return {f.name for f in INFO_FIELDS if f.when in keep}


def table() -> str:
    """The info dict's table (reStructuredText), for the env card."""
    rows = [(f.name, f.unit, f.meaning + ("" if f.when == "always" else f" [{f.when}]"))
            for f in INFO_FIELDS]  # fmt: skip
    return rst_table(("key", "unit", "meaning"), rows)
