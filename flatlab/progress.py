"""Progress lines for long work, on stderr.

The command reports a long job (a Monte Carlo sweep, a large run) with one line every
few seconds: what is done out of what, the time spent and an estimate of the time
left. The lines go to stderr only when it is a terminal, so pipes, ``--json``
consumers and logs see nothing unless asked: ``FLATLAB_PROGRESS=1`` forces the lines
on (a CI log), ``FLATLAB_PROGRESS=0`` or the command's ``--quiet`` turns them off.
"""

from __future__ import annotations

import os
import sys
import time
from typing import TextIO

__all__ = ["Progress", "progress_wanted", "ENV"]

#: Environment variable that forces the lines on (``1``) or off (``0``).
ENV = "FLATLAB_PROGRESS"


def progress_wanted(stream: TextIO | None = None, quiet: bool = False) -> bool:
    """Whether to print progress lines on ``stream`` (default stderr).

    ``quiet`` wins; then ``FLATLAB_PROGRESS`` (``1``/``0``); else whether the stream
    is a terminal.

    Parameters
    ----------
    stream : file, optional
        Where the lines would go; default ``sys.stderr``.
    quiet : bool
        The command's ``--quiet``.

    Returns
    -------
    bool
    """
    if quiet:
        return False
    forced = os.environ.get(ENV, "").strip()
    if forced in ("0", "1"):
        return forced == "1"
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # a closed or odd stream
        return False


class Progress:
    """Prints ``flatlab: LABEL: done/total UNIT (pct %), t s, about r s left``.

    Call the object with the count done so far; a line is printed at most every
    ``interval`` seconds, and always when the count reaches the total.

    Parameters
    ----------
    label : str
        What is being done ("Monte Carlo").
    total : int
        The count at the end, >= 1.
    unit : str
        What is counted ("trials").
    enabled : bool
        False: the object does nothing (the caller's ``--quiet``).
    interval : float
        Smallest time between two lines, s.
    stream : file, optional
        Default stderr.
    """

    def __init__(self, label: str, total: int, unit: str, *, enabled: bool = True,
                 interval: float = 2.0, stream: TextIO | None = None) -> None:
        self.label, self.total, self.unit = label, max(1, int(total)), unit
        self.enabled, self.interval = enabled, float(interval)
        self.stream = stream
        self.start = time.monotonic()
        self.last = -float("inf")

    def __call__(self, done: int, total: int | None = None) -> None:
        if not self.enabled or done <= 0:
            return
        if total is not None:
            self.total = max(1, int(total))
        now = time.monotonic()
        finished = done >= self.total
        if not finished and now - self.last < self.interval:
            return
        self.last = now
        spent = now - self.start
        line = (f"flatlab: {self.label}: {done}/{self.total} {self.unit} "
                f"({100.0 * done / self.total:.0f}%), {spent:.0f} s")
        if 0 < done < self.total:
            line += f", about {spent * (self.total - done) / done:.0f} s left"
        print(line, file=self.stream or sys.stderr, flush=True)
