"""Plug-in localizers: the protocol, the prior they are given, the registry of names.

A localizer is anything with ``localize(frame, pixel_mm, prior) -> LocalizationResult``
(:class:`PluginLocalizer`): ``frame`` is the uint8 (H, W) B-mode frame, ``pixel_mm`` its pixel
spacing, ``prior`` a :class:`LocalizerPrior` (what the robot and the tracker know before this
frame). It returns a :class:`~needle_gym.localization.types.LocalizationResult`; only
``detected``, ``tip_px`` or ``tip_mm``, ``angle_deg``, ``confidence`` and ``reason`` are read
(:func:`detection` builds one from those).

Chosen by name (``localizer.name`` in the config, or ``gym.make("NeedleInsert-v0",
localizer=...)``):

- ``gabor`` (the default): the paper's two-stage Gabor localizer in ``localizer.mode``;
- ``fast``, ``faithful``: the same with that mode;
- ``hough``: the classical baseline (:class:`~needle_gym.localization.hough.HoughLocalizer`);
- ``cnn``: the learned localizer (:class:`~needle_gym.localization.cnn.CNNLocalizer`; its
  weights ship in the package, made by ``needle-gym train-localizer``);
- ``oracle``, ``surrogate``: no frame is localized; they select ``env.sensing`` of that name
  (:func:`route_sensing`; see :mod:`needle_gym.envs.sensing`);
- ``"module:Class"``: a class (built with no arguments) or an instance in an importable module.

:class:`GuardedLocalizer` wraps a plug-in: whatever it raises or returns that is not a finite
detection becomes a not-detected result with the reason, never a crash or a NaN downstream.
"""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np

from needle_gym.config import LOCALIZER_NAMES, LocalizerConfig, SimConfig
from needle_gym.localization.cnn import shipped_localizer
from needle_gym.localization.hough import HoughLocalizer
from needle_gym.localization.localizer import Localizer
from needle_gym.localization.types import LocalizationResult
from needle_gym.registry import load_entry_point

__all__ = [
    "BUILTIN_LOCALIZERS",
    "GaborPlugin",
    "GuardedLocalizer",
    "LocalizerPrior",
    "PluginLocalizer",
    "SENSING_LOCALIZERS",
    "check_result",
    "detection",
    "load_localizer",
    "make_localizer",
    "route_sensing",
    "split_localizer",
]

SENSING_LOCALIZERS = ("oracle", "surrogate")  # names that select env.sensing, no frame localizer
BUILTIN_LOCALIZERS = LOCALIZER_NAMES  # gabor, ..., cnn, cnn_onnx, oracle, surrogate


@dataclass(frozen=True)
class LocalizerPrior:
    """What is known before a frame is localized (image frame; any of it may be None).

    Attributes:
        planned_angle_deg: the robot's planned insertion angle as it believes it in the image
            (through its calibration); the built-in localizers' reference angle.
        planned_entry_mm: the robot's entry point in the image, likewise.
        predicted_tip_mm: the Kalman tracker's prediction of the tip for this frame.
        previous: the last frame's result when it was a detection (its ``angle_deg`` is the
            tracked angle); the fast Gabor mode searches near its axis first.
        depth_mm: the robot encoder's inserted depth.
    """

    planned_angle_deg: float | None = None
    planned_entry_mm: np.ndarray | None = None
    predicted_tip_mm: np.ndarray | None = None
    previous: LocalizationResult | None = None
    depth_mm: float | None = None


@runtime_checkable
class PluginLocalizer(Protocol):
    """A needle localizer: one frame in, one detection out."""

    def localize(self, frame: np.ndarray, pixel_mm: float,
                 prior: LocalizerPrior) -> LocalizationResult:  # fmt: skip
        """Find the needle's tip in ``frame`` (uint8, (H, W)).

        Args:
            frame: the B-mode frame, uint8 (H, W); pixels are (col, row), row 0 at the probe.
            pixel_mm: its pixel spacing (mm per px, both axes).
            prior: what the robot and the tracker know before this frame.

        Returns:
            A result with ``detected``; when detected, ``tip_px`` (col, row) or ``tip_mm``
            (the other is filled in), ``angle_deg`` (degrees from +x toward +y; None: the
            planned angle is reported) and ``confidence`` in [0, 1]; when not, a ``reason``.
        """
        ...


def detection(tip_px: Any, pixel_mm: float, angle_deg: float | None, confidence: float = 1.0,
              reason: str = "") -> LocalizationResult:  # fmt: skip
    """A detection at ``tip_px`` (col, row), or a not-detected result when ``tip_px`` is None."""
    if tip_px is None:
        return LocalizationResult(False, None, None, None, None, None, None, 0.0,
                                  reason or "not detected", {})  # fmt: skip
    tip = np.asarray(tip_px, dtype=float).reshape(2)
    return LocalizationResult(True, tip, tip * pixel_mm, angle_deg, None, None, None,
                              float(confidence), reason, {})  # fmt: skip


def _missed(reason: str) -> LocalizationResult:
    return LocalizationResult(False, None, None, None, None, None, None, 0.0, reason, {})


def _point(value: Any) -> np.ndarray | None:
    """A finite (2,) float array, or None."""
    try:
        p = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    return p if p.shape == (2,) and bool(np.all(np.isfinite(p))) else None


def check_result(result: Any, pixel_mm: float, prior: LocalizerPrior,
                 name: str = "localizer") -> LocalizationResult:  # fmt: skip
    """A plug-in's answer as a sound result: a good detection unchanged (the same object), the
    missing tip unit or angle filled in, and anything else a not-detected one with the reason."""
    if not isinstance(result, LocalizationResult):
        return _missed(f"{name} returned {type(result).__name__}, not a LocalizationResult")
    if not result.detected:
        if result.tip_px is None and result.tip_mm is None and result.reason:
            return result
        return _missed(result.reason or f"{name}: not detected")
    tip_px, tip_mm = _point(result.tip_px), _point(result.tip_mm)
    if result.tip_px is not None and tip_px is None or result.tip_mm is not None and tip_mm is None:
        return _missed(f"{name} returned a tip that is not 2 finite numbers")
    if tip_px is None and tip_mm is None:
        return _missed(f"{name} returned a detection without a tip")
    angle = result.angle_deg
    if angle is None:
        angle = prior.planned_angle_deg
    try:
        angle_ok = angle is not None and bool(np.isfinite(float(angle)))
    except (TypeError, ValueError):
        angle_ok = False
    if not angle_ok:
        return _missed(f"{name} returned angle_deg={result.angle_deg!r}, not a finite number")
    try:
        conf = float(result.confidence)
    except (TypeError, ValueError):
        conf = float("nan")
    if not np.isfinite(conf):
        return _missed(f"{name} returned confidence={result.confidence!r}, not a finite number")
    if (result.tip_px is not None and result.tip_mm is not None
            and result.angle_deg is not None and 0.0 <= conf <= 1.0):  # fmt: skip
        return result  # sound as it is: the same object
    return replace(
        result,
        tip_px=tip_mm / pixel_mm if tip_px is None else tip_px,
        tip_mm=tip_px * pixel_mm if tip_mm is None else tip_mm,
        angle_deg=float(angle),
        confidence=float(np.clip(conf, 0.0, 1.0)),
    )


class GuardedLocalizer:
    """A plug-in whose exceptions and unsound answers become not-detected results.

    Args:
        plugin: anything with the :class:`PluginLocalizer` method.
        name: how the reasons name it.
    """

    def __init__(self, plugin: Any, name: str = "localizer") -> None:
        self.plugin = plugin
        self.name = name

    def localize(self, frame: np.ndarray, pixel_mm: float,
                 prior: LocalizerPrior) -> LocalizationResult:  # fmt: skip
        try:
            result = self.plugin.localize(frame, pixel_mm, prior)
        except Exception as exc:  # noqa: BLE001 - a plug-in's failure is a miss, not a crash
            return _missed(f"{self.name} raised {type(exc).__name__}: {exc}")
        return check_result(result, pixel_mm, prior, self.name)


class GaborPlugin:
    """The paper's Gabor localizer (:class:`~needle_gym.localization.localizer.Localizer`)
    behind the plug-in protocol: the prior's planned angle is its reference angle, the previous
    detection its temporal prior.

    Args:
        cfg: localizer settings (defaults if None).
        mode: ``"fast"`` or ``"faithful"`` (None: ``cfg.mode``).
    """

    def __init__(self, cfg: LocalizerConfig | None = None, mode: str | None = None) -> None:
        self.cfg = cfg or LocalizerConfig()
        self.mode = mode or self.cfg.mode
        self._by_pixel: dict[float, Any] = {}

    def localizer(self, pixel_mm: float) -> Any:
        """The :class:`Localizer` for frames of this pixel spacing (made once, kept)."""

        if pixel_mm not in self._by_pixel:
            self._by_pixel[pixel_mm] = Localizer(self.cfg, pixel_mm=pixel_mm, mode=self.mode)
        return self._by_pixel[pixel_mm]

    def localize(self, frame: np.ndarray, pixel_mm: float,
                 prior: LocalizerPrior) -> LocalizationResult:  # fmt: skip
        loc = self.localizer(float(pixel_mm))
        entry = prior.planned_entry_mm
        entry_px = None if entry is None else np.asarray(entry, float) / float(pixel_mm)
        return loc.localize(frame, prior.planned_angle_deg, prior=prior.previous,
                            entry_px=entry_px)  # fmt: skip


def _choices() -> str:
    return ", ".join(BUILTIN_LOCALIZERS) + ", or 'module:Class'"


def load_localizer(spec: str) -> Any:
    """The object a ``"module:Class"`` string names (imported; not yet instantiated).

    Raises:
        ValueError: the string is not ``module:attr``, or the module or the name cannot be
            loaded (the message names the string and the import error).
    """
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"localizer {spec!r}: expected one of {_choices()}")
    try:
        obj = load_entry_point(spec)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"localizer {spec!r} could not be loaded: "
                         f"{type(exc).__name__}: {exc}") from None  # fmt: skip
    return obj


def _instance(obj: Any, label: str) -> Any:
    """A class built with no arguments, or an instance, checked for ``localize``."""

    if inspect.isclass(obj):
        try:
            obj = obj()
        except Exception as exc:
            raise ValueError(f"localizer {label}: building it with no arguments failed: "
                             f"{type(exc).__name__}: {exc}") from exc  # fmt: skip
    if isinstance(obj, Localizer):  # the built-in class itself: behind its adapter
        gabor = GaborPlugin(obj.cfg, obj.mode)
        gabor._by_pixel[obj.pixel_mm] = obj
        return gabor
    if not callable(getattr(obj, "localize", None)):
        raise ValueError(f"localizer {label}: {type(obj).__name__} has no localize(frame, "
                         "pixel_mm, prior) method")  # fmt: skip
    return obj


def make_localizer(spec: Any, cfg: LocalizerConfig | None = None) -> Any:
    """The frame localizer a spec names, guarded; None for ``oracle`` and ``surrogate``.

    Args:
        spec: a built-in name, a ``"module:Class"`` string, a class (built with no arguments)
            or an instance with ``localize(frame, pixel_mm, prior)``.
        cfg: the localizer config (the Gabor modes and the Hough baseline read it).

    Raises:
        ValueError: an unknown name (the message lists the choices), a ``module:Class`` that
            does not import, or an object without ``localize``; ``cnn`` without its weights
            (:class:`~needle_gym.localization.cnn.WeightsMissing`, a ValueError too).
    """
    cfg = cfg or LocalizerConfig()
    if isinstance(spec, str):
        if spec in SENSING_LOCALIZERS:
            return None
        if spec == "gabor":
            return GuardedLocalizer(GaborPlugin(cfg), "gabor")
        if spec in ("fast", "faithful"):
            return GuardedLocalizer(GaborPlugin(cfg, spec), spec)
        if spec == "hough":

            return GuardedLocalizer(HoughLocalizer.from_config(cfg), "hough")
        if spec in ("cnn", "cnn_onnx"):  # no weights: WeightsMissing, naming the command
            return GuardedLocalizer(shipped_localizer("onnx" if spec == "cnn_onnx" else "torch"),
                                    spec)  # fmt: skip
        if ":" not in spec:
            raise ValueError(f"localizer={spec!r}: expected one of {_choices()}")
        return GuardedLocalizer(_instance(load_localizer(spec), repr(spec)), spec)
    if spec is None:
        raise ValueError(f"localizer=None: expected one of {_choices()}, a class or an instance")
    label = getattr(spec, "__name__", type(spec).__name__)
    return GuardedLocalizer(_instance(spec, label), label)


def split_localizer(sections: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """``gym.make``'s ``localizer=`` keyword as a config section and an object.

    A string becomes ``{"name": ...}``; a mapping stays a section override; anything else (a
    class or an instance) is returned apart, the sections without it.
    """
    value = sections.get("localizer")
    if value is None or isinstance(value, Mapping):
        return sections, None
    rest = {k: v for k, v in sections.items() if k != "localizer"}
    if isinstance(value, str):
        return {**rest, "localizer": {"name": value}}, None
    return rest, value


def route_sensing(cfg: SimConfig) -> SimConfig:
    """The config with ``localizer.name`` ``oracle`` or ``surrogate`` routed to ``env.sensing``.

    Raises:
        ValueError: ``env.sensing`` already says another non-image mode, or a frame localizer
            is named while ``env.sensing`` makes no frame.
    """
    name, sensing = cfg.localizer.name, cfg.env.sensing
    if name in SENSING_LOCALIZERS:
        if sensing not in ("image", name):
            raise ValueError(f"localizer.name={name!r} and env.sensing={sensing!r} disagree")
        return cfg if sensing == name else cfg.replace(env={"sensing": name})
    if sensing != "image" and name != "gabor":
        raise ValueError(f"localizer.name={name!r} localizes frames, which "
                         f"env.sensing={sensing!r} does not make")  # fmt: skip
    return cfg
