"""Progress on long work that reads well in a log as on a terminal.

On a terminal, a tqdm bar redrawn at most every ``min_interval_s``; when the stream is not a
terminal (``make run > run.log 2>&1``, a CI job) a plain line each ``every_pct`` per cent or each
``every_s`` seconds, whichever comes first, and no carriage returns::

    for case in with_progress(cases, desc="evaluate"):
        ...
    bar = ProgressReporter(len(jobs), desc="episodes", unit="episodes")
    bar.advance(); bar.close()
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")


class ProgressReporter:
    """Shows how many of ``total`` steps are done.

    Args:
        total: The step count at the end.
        initial: Steps already done (a resumed run).
        stream: Where to write; stderr by default.
        min_interval_s: Terminal: the shortest time between two redraws.
        every_pct: Not a terminal: a line each time this share of ``total`` is crossed.
        every_s: Not a terminal: a line at least this often while steps advance.
        clock: The time source (seconds); for tests.
        desc: What the steps are of (the line's first word).
        unit: What is counted (``steps``, ``episodes``, ...).
        disable: Report nothing.
    """

    def __init__(self, total: int, initial: int = 0, stream: TextIO | None = None,
                 min_interval_s: float = 2.0, every_pct: float = 10.0, every_s: float = 30.0,
                 clock: Callable[[], float] = time.monotonic,
                 desc: str = "training", unit: str = "steps",
                 disable: bool = False) -> None:  # fmt: skip
        self.total, self.n, self.desc, self.unit = max(int(total), 1), initial, desc, unit
        self.stream = sys.stderr if stream is None else stream
        self.every_pct, self.every_s, self.clock = every_pct, every_s, clock
        self._start = self._last_time = clock()
        self._start_n = self._printed_n = initial
        self._next_pct = self._pct_after(initial)
        self.bar: Any = None
        self.disabled = disable
        if disable:
            return
        if _is_tty(self.stream):
            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit.rstrip("s") or unit,
                            file=self.stream, mininterval=min_interval_s)  # fmt: skip

    def _pct_after(self, n: int) -> float:
        done = 100.0 * n / self.total
        return (int(done // self.every_pct) + 1) * self.every_pct

    def update(self, n: int) -> None:
        """Record that ``n`` steps (a running total) are done."""
        if n <= self.n:
            return
        self.n = n
        if self.disabled:
            return
        if self.bar is not None:
            self.bar.update(n - self.bar.n)  # tqdm redraws only after mininterval
            return
        now = self.clock()
        # PPO may pass the total to finish its rollout: past it, a line every every_s only
        crossed = self._next_pct <= min(100.0 * n / self.total, 100.0)
        if crossed or now - self._last_time >= self.every_s:
            self._line(now)

    def _line(self, now: float) -> None:
        elapsed = max(now - self._start, 1e-9)
        rate = (self.n - self._start_n) / elapsed
        eta = max(self.total - self.n, 0) / rate if rate > 0 else float("inf")
        rate_text = f"{rate:.0f}" if rate >= 10 else f"{rate:.2g}"
        self.stream.write(f"{self.desc}: {self.n}/{self.total} {self.unit} "
                          f"({100.0 * self.n / self.total:.0f}%), {rate_text} {self.unit}/s, "
                          f"elapsed {elapsed:.0f} s, eta {eta:.0f} s\n")  # fmt: skip
        self.stream.flush()
        self._last_time, self._printed_n = now, self.n
        self._next_pct = self._pct_after(self.n)

    def advance(self, k: int = 1) -> None:
        """Record ``k`` more done (tqdm's ``update``)."""
        self.update(self.n + k)

    def close(self) -> None:
        """End the display (a last line if the last one is not at the end)."""
        if self.disabled:
            return
        if self.bar is not None:
            self.bar.close()
        elif self._printed_n != self.n:
            self._line(self.clock())


def _is_tty(stream: TextIO) -> bool:
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def with_progress(iterable: Iterable[T], desc: str, total: int | None = None, unit: str = "it",
                  disable: bool = False, stream: TextIO | None = None) -> Iterator[T]:  # fmt: skip
    """``iterable``'s items, reporting how many are done (``total``: its length by default)."""
    if disable:
        yield from iterable
        return
    items = iterable if total is not None else list(iterable)
    count = total if total is not None else len(items)  # type: ignore[arg-type]
    bar = ProgressReporter(count, stream=stream, desc=desc, unit=unit)
    try:
        for item in items:
            yield item
            bar.advance()
    finally:
        bar.close()
