"""Progress of long work on stderr: a bar on a terminal, plain log lines elsewhere.

Modes (``--progress`` on the command line, ``progress=`` in Python):

``auto`` (default, also ``None``)
    a bar when the stream is a terminal; otherwise (nohup, CI, a pipe into a log) a plain line
    about every 10 s once the work has run that long, and a last line when it ends -- work
    that finishes in under 10 s prints nothing.
``bar`` (also ``True``)
    the one-line bar, redrawn in place.
``log``
    the plain lines, whatever the stream.
``none`` (also ``False``)
    nothing.

A log line names the phase, the count done of the total, the elapsed time and the ETA::

    grid (phase 1 of 2): 120/363 scenarios (33%), elapsed 1m40s, ETA 3m22s

>>> import io
>>> out = io.StringIO()
>>> with Progress(3, "rows", mode="log", stream=out, log_interval=0) as p:
...     for _ in range(3):
...         p.update(1)
>>> p.done, out.getvalue().splitlines()[-1].startswith("rows: 3/3 (100%), done in")
(3, True)
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TextIO

from .errors import InvalidArgumentError, InvalidTypeError

__all__ = ["MODES", "Progress", "ProgressCallback", "format_duration", "progress_mode"]

#: the accepted modes
MODES = ("auto", "bar", "log", "none")
#: seconds between two log lines (about every 10 s)
LOG_INTERVAL = 10.0


def progress_mode(value: bool | str | None) -> str:
    """Normalise ``None``/``True``/``False``/a mode name to one of :data:`MODES`."""
    if value is None:
        return "auto"
    if value is True:
        return "bar"
    if value is False:
        return "none"
    if isinstance(value, str):
        v = value.strip().lower()
        if v in MODES:
            return v
        raise InvalidArgumentError(f"progress must be one of {', '.join(MODES)}, got {value!r}",
                                   parameter="progress")
    raise InvalidTypeError(f"progress must be None, a bool or one of {', '.join(MODES)}, "
                           f"got {type(value).__name__}")


def format_duration(seconds: float) -> str:
    """``"8s"``, ``"3m05s"``, ``"1h02m"`` (``"?"`` for an unknown duration)."""
    if not math.isfinite(seconds) or seconds < 0:
        return "?"
    s = round(float(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


class Progress:
    """Counts, percentage, elapsed time and ETA of one phase of work.

    Parameters
    ----------
    total : int
        Units of work (scenarios, table rows ...).
    desc : str
        The phase, printed first on every line (e.g. ``"grid (phase 1 of 2)"``).
    mode : {"auto", "bar", "log", "none"}, bool or None
        See the module docstring (``None`` = ``"auto"``).
    enabled : bool or None
        Older spelling of ``mode`` (``True`` = bar, ``False`` = none, ``None`` = auto).
    unit : str
        What is counted, shown after the count in log lines (e.g. ``"scenarios"``).
    stream : file, optional
        Default ``sys.stderr``.
    min_interval, log_interval : float
        Seconds between bar redraws / log lines (default :data:`LOG_INTERVAL`, 10 s).
    clock : callable, optional
        Monotonic clock in seconds (for tests).
    """

    def __init__(self, total: int, desc: str = "", *, mode: bool | str | None = None,
                 enabled: bool | None = None, unit: str = "", stream: TextIO | None = None,
                 min_interval: float = 0.2,
                 log_interval: float | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.total = int(total)
        self.desc = desc
        self.unit = unit
        self.stream = stream or sys.stderr
        m = progress_mode(enabled if mode is None else mode)
        if m == "auto":
            isatty = getattr(self.stream, "isatty", None)
            m = "bar" if (isatty is not None and isatty()) else "log"
        self.mode = m
        self.done = 0
        self.min_interval = min_interval
        self.log_interval = LOG_INTERVAL if log_interval is None else float(log_interval)
        self._clock = clock
        self._t0 = clock()
        self._last = self._t0
        self._lines = 0

    @property
    def enabled(self) -> bool:
        """Whether anything is shown."""
        return self.mode != "none"

    def __enter__(self):
        self._t0 = self._last = self._clock()
        if self.mode == "bar":
            self._draw_bar(force=True)
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.mode == "bar":
            self._draw_bar(force=True)
            self.stream.write("\n")
            self.stream.flush()
        elif self.mode == "log" and self._lines:
            # a closing line only for work that has already reported (short work stays quiet)
            self._log(final=exc_type is None)
        return False

    def update(self, n: int = 1) -> None:
        self.done += n
        if self.mode == "bar":
            self._draw_bar()
        elif self.mode == "log":
            now = self._clock()
            if now - self._last >= self.log_interval:
                self._log(now=now)

    # ------------------------------------------------------------------ text
    def _numbers(self, now: float):
        el = now - self._t0
        frac = self.done / self.total if self.total else 1.0
        eta = (el / self.done * (self.total - self.done)) if self.done else float("nan")
        return el, frac, eta

    def line(self, *, now: float | None = None, final: bool = False) -> str:
        """The plain log line for the current state."""
        now = self._clock() if now is None else now
        el, frac, eta = self._numbers(now)
        unit = f" {self.unit}" if self.unit else ""
        head = f"{self.desc}: " if self.desc else ""
        text = f"{head}{self.done}/{self.total}{unit} ({100 * frac:.0f}%), "
        if final:
            return text + f"done in {format_duration(el)}"
        return text + f"elapsed {format_duration(el)}, ETA {format_duration(eta)}"

    def _log(self, *, now: float | None = None, final: bool = False) -> None:
        now = self._clock() if now is None else now
        self._last = now
        self._lines += 1
        self.stream.write(self.line(now=now, final=final) + "\n")
        self.stream.flush()

    def _draw_bar(self, force: bool = False) -> None:
        now = self._clock()
        if not force and now - self._last < self.min_interval and self.done < self.total:
            return
        self._last = now
        el, frac, eta = self._numbers(now)
        width = 28
        filled = int(width * frac)
        eta_s = "--:--" if math.isnan(eta) else f"{int(eta) // 60:02d}:{int(eta) % 60:02d}"
        self.stream.write(f"\r{self.desc} [{'#' * filled}{'.' * (width - filled)}] "
                          f"{self.done}/{self.total} {100 * frac:5.1f}% "
                          f"{el:6.1f}s elapsed, ETA {eta_s}")
        self.stream.flush()


class ProgressCallback:
    """A ``callback(done, total)`` for engine code that reports its own counts (the engine
    cannot import this module): each run of the work (``done`` from 1 up to ``total``) gets
    its own :class:`Progress` phase, opened at its first call and closed when ``done``
    reaches ``total`` -- or by :meth:`close` when the work stops early (an error).

    >>> import io
    >>> out = io.StringIO()
    >>> cb = ProgressCallback("log", "epochs", unit="epochs", stream=out, log_interval=0)
    >>> for i in range(1, 4):
    ...     cb(i, 3)
    >>> out.getvalue().splitlines()[-1].startswith("epochs: 3/3 epochs (100%), done in")
    True
    """

    def __init__(self, mode: bool | str | None = None, desc: str = "", *, unit: str = "",
                 stream: TextIO | None = None, log_interval: float | None = None):
        self.mode = progress_mode(mode)
        self.desc = desc
        self.unit = unit
        self.stream = stream
        self.log_interval = log_interval
        self._p: Progress | None = None

    @property
    def enabled(self) -> bool:
        return self.mode != "none"

    def __call__(self, done: int, total: int) -> None:
        if self.mode == "none":
            return
        if self._p is None:
            self._p = Progress(total, self.desc, mode=self.mode, unit=self.unit,
                               stream=self.stream, log_interval=self.log_interval)
            self._p.__enter__()
        self._p.update(done - self._p.done)
        if done >= total:
            self.close()

    def close(self, failed: bool = False) -> None:
        """End the current phase (``failed``: the work stopped before its total)."""
        if self._p is not None:
            p, self._p = self._p, None
            p.__exit__(RuntimeError if failed else None, None, None)
