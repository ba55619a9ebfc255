"""A minimal progress bar on stderr for the command line (no dependency)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``with Progress("label", total) as bar: ... bar.update(k)``: a bar on stderr, drawn only when
    stderr is a terminal or ``force`` is set, and only after ``delay`` seconds (quick work stays quiet)."""

    def __init__(self, label: str, total: int, *, force: bool = False, delay: float = 1.0, stream=None):
        self.label, self.total, self.done = label, max(int(total), 1), 0
        self.stream = stream or sys.stderr
        self.enabled = force or self.stream.isatty()
        self.start = time.monotonic()
        self.delay = delay
        self.drawn = False

    def __enter__(self):
        return self

    def update(self, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        elapsed = time.monotonic() - self.start
        if self.enabled and (elapsed >= self.delay or self.drawn):
            frac = self.done / self.total
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label} [{bar:<30}] {self.done}/{self.total} {elapsed:5.1f}s")
            self.stream.flush()
            self.drawn = True

    def __exit__(self, *exc):
        if self.drawn:
            self.stream.write("\n")
            self.stream.flush()
