"""The ``needle-gym`` command line: one subcommand per program (``python -m needle_gym`` too).

    needle-gym --help                 # the subcommands
    needle-gym benchmark --json       # PD in the paper's five media
    needle-gym localize FRAMES_DIR    # the localizer on your own frames

Each subcommand is a module of :mod:`needle_gym.commands` with a ``main(argv) -> int``; it is
imported only when it runs, so ``--help`` stays fast and an optional extra (stable-baselines3
for ``train``) is needed only by the subcommand that uses it. ``scripts/*.py`` are thin wrappers
over the same modules.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

from needle_gym import __version__
from needle_gym.io import running

# name -> (module under needle_gym.commands, one line for --help)
COMMANDS: dict[str, tuple[str, str]] = {
    "benchmark": ("benchmark", "benchmark agents in scenarios, or the env's speed (--speed)"),
    "robustness": ("robustness", "perturbation sweeps: breaking points per axis and localizer"),
    "localize": ("localize", "localize the needle in your own frames or video"),
    "evaluate-localizer": ("evaluate_localizer", "localizer accuracy and speed on rendered frames"),
    "evaluate-target": ("evaluate_target", "target detector accuracy per medium on frames"),
    "timing": ("timing", "Table I: step times, bin packing and executor throughput"),
    "tracking-study": ("tracking_study", "the paper's Kalman tracking study (Q/R tuning)"),
    "simulate": ("simulate_insertion", "one insertion and retraction: mesh, forces, trajectory"),
    "validate-physics": ("validate_physics", "FEM and coupling checks against analytic answers"),
    "validate-ultrasound": ("validate_ultrasound", "renderer checks: speckle, PSF, needle echo"),
    "headroom": ("headroom", "which scenarios leave room for learning (from a test run)"),
    "sweep-constant": ("sweep_constant", "how often a blind constant action succeeds"),
    "tune-classical": ("tune_classical", "tune PD, PID and the dwell rule per scenario (Optuna)"),
    "train": ("train", "train a stable-baselines3 policy (needs the 'rl' extra)"),
    "train-localizer": ("train_localizer", "train the CNN needle localizer on rendered frames"),
    "export-localizer": ("export_localizer", "export the CNN localizer to ONNX (onnxruntime)"),
    "train-queue": ("train_queue", "train every learned agent over its seeds, journaled"),
    "fit-surrogate": ("fit_surrogate", "fit sensing=surrogate's model on image-loop frames"),
    "compare-runs": ("compare_runs", "two benchmark runs of the same episodes, figure by figure"),
    "report": ("report", "publish a benchmark run to a docs page (--markdown docs/results.md)"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = [
        "usage: needle-gym COMMAND [options]   (needle-gym COMMAND --help for its options)",
        "",
        "Ultrasound-guided robotic needle insertion: environment, localizer, benchmarks.",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {summary}" for name, (_, summary) in COMMANDS.items()]
    return "\n".join(lines)


def run_command(name: str, argv: Sequence[str] | None = None) -> int:
    """Run subcommand ``name`` with ``argv`` (its own options); returns the exit code."""
    if name not in COMMANDS:
        raise ValueError(f"unknown command {name!r}; one of: {', '.join(COMMANDS)}")
    module = importlib.import_module(f"needle_gym.commands.{COMMANDS[name][0]}")
    with running(["needle-gym", name, *(argv or [])]):
        return int(module.main(list(argv or []), prog=f"needle-gym {name}") or 0)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(usage())
        return 0 if args else 2
    if args[0] == "--version":

        print(f"needle-gym {__version__}")
        return 0
    if args[0] not in COMMANDS:
        print(f"needle-gym: unknown command {args[0]!r}\n\n{usage()}", file=sys.stderr)
        return 2
    return run_command(args[0], args[1:])


if __name__ == "__main__":
    sys.exit(main())
