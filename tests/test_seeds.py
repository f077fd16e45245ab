"""The three seed streams: train, tune and test never meet, and each command keeps to its own."""

from __future__ import annotations

import numpy as np
import pytest

from needle_gym.seeds import (
    BLOCK,
    SPLIT_BASE,
    SPLIT_END,
    SPLITS,
    blocks,
    check_split,
    draw_seed,
    split_of,
    split_seed,
)


def test_the_streams_are_disjoint_ranges_that_cover_every_block():
    spans = sorted((SPLIT_BASE[s], SPLIT_END[s]) for s in SPLITS)
    assert all(end <= start for (_, end), (start, _) in zip(spans, spans[1:], strict=False))
    assert spans[-1][1] <= 2**31  # a seed numpy and gymnasium both take
    for split in SPLITS:
        first, last = split_seed(split, 0, 0), split_seed(split, blocks(split) - 1, BLOCK - 1)
        assert (first, last + 1) == (SPLIT_BASE[split], SPLIT_END[split])
        assert split_of(first) == split_of(last) == split


def test_no_block_and_index_of_one_split_is_a_seed_of_another():
    rng = np.random.default_rng(0)
    for split in SPLITS:
        b = rng.integers(0, blocks(split), 500)
        i = rng.integers(0, BLOCK, 500)
        assert {split_of(split_seed(split, int(x), int(y))) for x, y in zip(b, i, strict=True)} \
            == {split}  # fmt: skip
    with pytest.raises(ValueError, match="blocks are"):
        split_seed("tune", blocks("tune"), 0)  # one block past the end would be test's
    with pytest.raises(ValueError, match="index"):
        split_seed("test", 0, BLOCK)


def test_seeds_drawn_inside_training_stay_in_the_train_split():
    rng = np.random.default_rng(1)
    assert {split_of(draw_seed(rng, "train")) for _ in range(2000)} == {"train"}


def test_training_refuses_the_test_split():
    with pytest.raises(ValueError, match="the test split is for the reported benchmark only"):
        check_split("test", ("train", "tune"), "training")
    assert check_split("tune", ("train", "tune"), "training") == "tune"


def test_the_tune_split_keeps_the_seeds_of_the_benchmark_before_the_splits():
    # runs measured before the splits (benchmark seed s, episode i: 10^9 + 10^5 s + i) are tune's
    assert split_seed("tune", 3, 7) == 1_000_000_000 + 3 * 100_000 + 7


def test_a_benchmark_records_its_split_in_its_results_and_report():
    # built, not run: no unit test plays an episode of the test split
    from needle_gym.benchmark.report import BenchmarkResult, report_markdown
    from needle_gym.envs.scenarios import get_scenario

    result = BenchmarkResult([get_scenario("default")], ["pd"], {"default": 0}, 7, "serial", [],
                             [], 0.0, split="test")  # fmt: skip
    assert result.to_json()["split"] == "test" and result.to_json()["seed"] == 7
    assert f"the `test` split's block 7 (reset seeds from {split_seed('test', 7, 0):,})" in \
        report_markdown(result)  # fmt: skip
