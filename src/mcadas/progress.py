"""A dependency-free progress bar for long work (stderr; quiet when not a terminal).

>>> with Progress(3, "rows", enabled=False) as bar:
...     for _ in range(3):
...         bar.update(1)
>>> bar.done
3
"""

from __future__ import annotations

import sys
import time


class Progress:
    """Counts, percentage, rate and ETA on one line of stderr.

    ``enabled=None`` shows the bar only when stderr is a terminal, so logs and CI stay clean.
    """

    def __init__(self, total: int, desc: str = "", *, enabled: bool | None = None,
                 stream=None, min_interval: float = 0.2):
        self.total = int(total)
        self.desc = desc
        self.stream = stream or sys.stderr
        self.enabled = (self.stream.isatty() if enabled is None else enabled)
        self.done = 0
        self.min_interval = min_interval
        self._t0 = time.perf_counter()
        self._last = 0.0

    def __enter__(self):
        self._draw(force=True)
        return self

    def __exit__(self, *exc):
        self._draw(force=True)
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        return False

    def update(self, n: int = 1) -> None:
        self.done += n
        self._draw()

    def _draw(self, force: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if not force and now - self._last < self.min_interval and self.done < self.total:
            return
        self._last = now
        el = now - self._t0
        frac = self.done / self.total if self.total else 1.0
        width = 28
        filled = int(width * frac)
        eta = (el / self.done * (self.total - self.done)) if self.done else float("nan")
        eta_s = "--:--" if eta != eta else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        self.stream.write(f"\r{self.desc} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{self.done}/{self.total} {100 * frac:5.1f}% "
                          f"{el:6.1f}s elapsed, ETA {eta_s}")
        self.stream.flush()
