"""Progress for long steps: a bar on a terminal, a few lines in a log, nothing in CI or with --json."""
from __future__ import annotations

import os
import sys
import time


class Progress:
    """Callable progress(done, total). Mode 'bar' (TTY), 'lines' (every 25 %), or off."""

    def __init__(self, label: str, stream=None, mode: str | None = None):
        self.label = label
        self.stream = stream or sys.stderr
        if mode is None:
            if os.environ.get("CI"):
                mode = "off"
            elif hasattr(self.stream, "isatty") and self.stream.isatty():
                mode = "bar"
            else:
                mode = "lines"
        self.mode = mode
        self.t0 = time.perf_counter()
        self._next_line = 0.25

    def __call__(self, done: int, total: int) -> None:
        if self.mode == "off" or total <= 0:
            return
        f = min(1.0, done / total)
        el = time.perf_counter() - self.t0
        if self.mode == "bar":
            n = int(30 * f)
            self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * f:5.1f} % {el:6.1f} s")
            if f >= 1.0:
                self.stream.write("\n")
            self.stream.flush()
        elif f >= self._next_line or f >= 1.0:
            self.stream.write(f"{self.label}: {100 * f:.0f} % ({done}/{total}, {el:.1f} s)\n")
            self.stream.flush()
            while self._next_line <= f:
                self._next_line += 0.25
