"""Progress that reads well in a log: plain lines off a terminal, no carriage returns."""

from __future__ import annotations

import io

from needle_gym.progress import ProgressReporter, with_progress


def test_off_a_terminal_progress_is_plain_lines_at_each_tenth():
    out = io.StringIO()
    items = list(with_progress(range(50), desc="episodes", unit="episodes", stream=out))
    assert items == list(range(50))
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert [line.split(" (")[0] for line in lines] == [
        f"episodes: {n}/50 episodes" for n in range(5, 51, 5)
    ]


def test_a_disabled_reporter_writes_nothing():
    out = io.StringIO()
    assert list(with_progress("abc", desc="x", disable=True, stream=out)) == ["a", "b", "c"]
    bar = ProgressReporter(10, stream=out, disable=True)
    bar.advance(3)
    bar.close()
    assert out.getvalue() == ""


def test_a_slow_run_reports_every_interval_and_ends_with_its_total():
    now = [0.0]
    out = io.StringIO()
    bar = ProgressReporter(1000, stream=out, desc="cells", unit="cells", every_s=30.0,
                           clock=lambda: now[0])  # fmt: skip
    for _ in range(3):
        now[0] += 31.0
        bar.advance()
    bar.close()
    lines = out.getvalue().splitlines()
    assert [line.split(" (")[0] for line in lines] == [f"cells: {n}/1000 cells" for n in (1, 2, 3)]
    assert lines[0].endswith("elapsed 31 s, eta 30969 s")
