"""The three seed streams, which never meet: ``train``, ``tune`` and ``test``.

- ``train`` (``[0, 10^9)``): training and fitting (the RL envs, the surrogate's recorded frames);
- ``tune`` (``[10^9, 1.5 x 10^9)``): every screen, tuning and development run, and the
  evaluations inside training: what a command runs unless told otherwise;
- ``test`` (``[1.5 x 10^9, 2 x 10^9)``): the reported benchmark, and nothing else. A command runs
  on it only when ``--split test`` is named, and records that it did.

Within a split, a benchmark's ``--seed`` picks a block of :data:`BLOCK` episodes: episode ``i`` of
block ``b`` resets with :func:`split_seed` ``(split, b, i) = base + b * BLOCK + i``, the same in
every scenario and for every agent (paired comparisons). ``tune`` block 0 holds the seeds that the
benchmark's seed 0 named before the splits existed.
"""

from __future__ import annotations

SPLITS = ("train", "tune", "test")
SPLIT_BASE = {"train": 0, "tune": 1_000_000_000, "test": 1_500_000_000}
SPLIT_END = {"train": 1_000_000_000, "tune": 1_500_000_000, "test": 2_000_000_000}
BLOCK = 100_000  # episodes a block holds


def blocks(split: str) -> int:
    """How many blocks ``split`` holds."""
    check_split(split)
    return (SPLIT_END[split] - SPLIT_BASE[split]) // BLOCK


def check_split(split: str, allowed: tuple[str, ...] = SPLITS, what: str = "") -> str:
    """``split``, or a ValueError that says which are allowed (``what``: who refuses)."""
    if split not in allowed:
        refused = f"{what} runs on {', '.join(allowed)}" if what else f"one of {', '.join(SPLITS)}"
        raise ValueError(f"split={split!r}: {refused}" + (
            "; the test split is for the reported benchmark only" if split == "test" else ""))
    return split


def split_seed(split: str, block: int, index: int) -> int:
    """The reset seed of episode ``index`` in block ``block`` of ``split``.

    Raises:
        ValueError: an unknown split, a block outside the split or an index outside the block.
    """
    n = blocks(split)
    if not (isinstance(block, int) and 0 <= block < n):
        raise ValueError(f"seed={block!r}: the {split} split's blocks are 0..{n - 1}")
    if not (isinstance(index, int) and 0 <= index < BLOCK):
        raise ValueError(f"episode index {index!r}: expected 0..{BLOCK - 1}")
    return SPLIT_BASE[split] + block * BLOCK + index


def split_of(seed: int) -> str:
    """The split a reset seed belongs to.

    Raises:
        ValueError: a seed outside every split.
    """
    for split in SPLITS:
        if SPLIT_BASE[split] <= seed < SPLIT_END[split]:
            return split
    raise ValueError(f"seed {seed} lies in no split (0..{SPLIT_END['test'] - 1})")


def draw_seed(rng, split: str) -> int:
    """A seed of ``split`` drawn from ``rng`` (a numpy Generator): what an env inside training
    (a scenario mixture, a vector env) resets with."""
    return int(rng.integers(SPLIT_BASE[check_split(split)], SPLIT_END[split]))
