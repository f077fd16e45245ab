"""Small output helpers for scripts: run folders, atomic writes, the trailing JSON line."""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from datetime import datetime
from pathlib import Path
from typing import Any


def new_run_dir(root: str | os.PathLike[str] = "runs") -> Path:
    """Create ``runs/<timestamp>/`` (with a suffix if that exists already) and return it."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(root) / stamp
    path, n = base, 1
    while path.exists():
        path, n = Path(f"{base}-{n}"), n + 1
    path.mkdir(parents=True)
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write a file so that readers see either the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode() if isinstance(data, str) else data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600: give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_savefig(fig: Any, path: str | os.PathLike[str], **kwargs: Any) -> Path:
    """Save a matplotlib figure atomically (format from the suffix), its folder made if new."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, **kwargs)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_png(path: str | os.PathLike[str], image: Any) -> Path:
    """Encode an image array as PNG (OpenCV channel order) and write it atomically."""
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise OSError(f"could not encode {path} as PNG")
    return atomic_write(path, buf.tobytes())


def write_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write dict rows as CSV atomically; the columns are the first row's keys."""
    if not rows:
        raise ValueError(f"no rows to write to {path}")
    lines: list[str] = []

    class _Sink:
        def write(self, s: str) -> None:
            lines.append(s)

    writer = csv.DictWriter(_Sink(), fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return atomic_write(path, "".join(lines))


def plain(value: Any) -> Any:
    """JSON-safe plain values: numpy scalars/arrays to Python, non-finite floats to None."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, Iterable) and not isinstance(value, str | bytes):
        return [plain(v) for v in value]
    return value


def write_json(path: str | os.PathLike[str], obj: Mapping[str, Any]) -> Path:
    """Write ``obj`` as indented JSON of plain values (see :func:`plain`), atomically."""
    return atomic_write(path, json.dumps(plain(obj), indent=1) + "\n")


def json_line(obj: Mapping[str, Any]) -> str:
    """One compact JSON line of plain values (what scripts print last with ``--json``)."""
    return json.dumps(plain(obj), separators=(", ", ": "))


def _cell(value: Any) -> str:
    if isinstance(value, list | tuple):  # an interval
        return "[" + ", ".join(_cell(v) for v in value) + "]"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def format_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A plain fixed-width text table."""
    cells = [[str(h) for h in headers]] + [
        [_cell(c) for c in row] for row in rows
    ]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*cells[0]), fmt.format(*("-" * w for w in widths))]
    out += [fmt.format(*r) for r in cells[1:]]
    return "\n".join(out)


def rst_table(headers: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A reStructuredText simple table (for docstrings: the env card)."""
    cells = [list(headers), *([str(c) for c in row] for row in rows)]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    rule = "  ".join("=" * w for w in widths)

    def line(row: Sequence[str]) -> str:
        return "  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip()

    return "\n".join([rule, line(cells[0]), rule, *map(line, cells[1:]), rule])


_running: list[list[str]] = []  # the command lines being run (cli.run_command), innermost last


@contextmanager
def running(command: Sequence[str]) -> Iterator[None]:
    """Within it, a page published without a command is stamped with ``command``: the whole
    command line whichever way it was started (``needle-gym NAME``, ``scripts/NAME.py``, a test)."""
    _running.append(list(command))
    try:
        yield
    finally:
        _running.pop()


def current_command() -> list[str]:
    """The command line being run: the innermost :func:`running`, else this process's own."""
    return list(_running[-1]) if _running else ["needle-gym", *sys.argv[1:]]
