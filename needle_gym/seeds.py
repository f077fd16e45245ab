"""The seeds of the benchmark's episodes, shared by the benchmark and by training.

Episode ``i`` of a benchmark seeded with ``seed`` resets with :func:`evaluation_seed` ``(seed,
i)``, the same in every scenario and for every agent (paired comparisons). Evaluation seeds lie
at and above :data:`EVAL_SEED_BASE`; training uses seeds below it (``needle-gym train`` refuses
others), so that no training episode is a benchmark episode.
"""

from __future__ import annotations

EVAL_SEED_BASE = 1_000_000_000  # training seeds lie below; evaluation seeds from here
SEEDS_PER_BENCHMARK = 100_000  # episodes a benchmark seed can hold (and benchmark seeds < 10^4)
MAX_BENCHMARK_SEED = 9_999


def evaluation_seed(seed: int, index: int) -> int:
    """The reset seed of episode ``index`` of a benchmark seeded with ``seed``:
    ``EVAL_SEED_BASE + seed * SEEDS_PER_BENCHMARK + index``.

    Raises:
        ValueError: a benchmark seed outside [0, 9999] or an index outside [0, 99999].
    """
    if not 0 <= seed <= MAX_BENCHMARK_SEED:
        raise ValueError(f"seed={seed}: benchmark seeds are 0..{MAX_BENCHMARK_SEED}")
    if not 0 <= index < SEEDS_PER_BENCHMARK:
        raise ValueError(f"episode index {index}: expected 0..{SEEDS_PER_BENCHMARK - 1}")
    return EVAL_SEED_BASE + seed * SEEDS_PER_BENCHMARK + index
