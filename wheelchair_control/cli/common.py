"""Small helpers shared by the command-line tools: one-line errors, progress, no overwrite."""

from __future__ import annotations

import os
from pathlib import Path
import sys
import time
from typing import Callable, Sequence, TextIO

from wheelchair_control.core.errors import WheelchairControlError

#: Exit status of a tool that was given bad input.
EXIT_BAD_INPUT = 2


def fail(err: BaseException | str, stream: TextIO | None = None) -> int:
    """Print ``prog: error: <one line>`` and return :data:`EXIT_BAD_INPUT`."""
    prog = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else 'wheelchair'
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    if isinstance(err, OSError) and err.filename and err.strerror:
        text = f'{err.filename}: {err.strerror}'
    print(f'{prog}: error: {text}', file=stream or sys.stderr)
    return EXIT_BAD_INPUT


def run_tool(parse_args: Callable[[Sequence[str] | None], object],
             run: Callable[[object], int], argv: Sequence[str] | None) -> int:
    """
    Parse ``argv`` and run a tool; bad input ends in one line on stderr and a non-zero status.

    Every tool's ``main`` is this call, so none of them shows a traceback for a bad file.
    """
    args = parse_args(argv)
    try:
        return run(args)
    except (WheelchairControlError, OSError) as err:
        return fail(err)
    except KeyboardInterrupt:
        return fail('interrupted')


def refuse_overwrite(path: str | Path, force: bool) -> None:
    """Raise if ``path`` exists and ``force`` is not set: nothing recorded is overwritten."""
    if Path(path).exists() and not force:
        raise WheelchairControlError(f'{path} exists; not overwriting it without --force')


class ProgressBar:
    """A minimal progress bar on stderr, redrawn at most every 0.2 s."""

    _MIN_REDRAW_S = 0.2

    def __init__(self, total: int, label: str = '', stream: TextIO | None = None) -> None:
        self.total = max(1, total)
        self.label = label
        self.done = 0
        self.stream = stream or sys.stderr
        self._last = 0.0
        self._start = time.monotonic()

    def advance(self, n: int = 1) -> None:
        """Count ``n`` more units of work done."""
        self.done = min(self.total, self.done + n)
        now = time.monotonic()
        if now - self._last >= self._MIN_REDRAW_S or self.done == self.total:
            self._last = now
            self._draw(now)

    def _draw(self, now: float) -> None:
        width = 30
        filled = int(width * self.done / self.total)
        elapsed = now - self._start
        self.stream.write(f'\r{self.label} [{"#" * filled}{"." * (width - filled)}] '
                          f'{self.done}/{self.total} {elapsed:5.1f}s')
        self.stream.flush()

    def close(self) -> None:
        """End the bar's line."""
        self.stream.write('\n')
        self.stream.flush()
