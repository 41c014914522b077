"""Vectorised parsing of whitespace-separated numeric tables, with cheap error location.

Fast path: numpy's C tokenizer (``np.loadtxt``) for regular tables.  Careful path: every
newline is replaced by ``" nan\\n"`` so that a single C-level
``np.fromstring`` pass yields all numbers *and* a NaN marker at each line end.  The distances
between markers are the per-line column counts, so the row structure is checked without any
Python loop.  Only when something is wrong do we re-scan (in chunks, then line by line inside
the first failing chunk) to name the offending line.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass

import numpy as np

from ..._atomic import atomic_write, atomic_write_many  # noqa: F401 - the package's one writer
from ...errors import FormatError

_CHUNK = 1 << 20


@dataclass
class Rows:
    """Parsed numeric rows of one file section.

    ``values`` is (rows x max_cols) float64 padded with NaN; ``ncols`` the column count of each
    row; ``line_of_row`` the 1-based file line of each row.
    """

    values: np.ndarray
    ncols: np.ndarray
    line_of_row: np.ndarray
    path: str

    def __len__(self) -> int:
        return len(self.ncols)

    def fail(self, row: int, message: str):
        raise FormatError(message, path=self.path, line=int(self.line_of_row[row]))

    def int_col(self, j: int, what: str, lo: int = 0, hi: int | None = None) -> np.ndarray:
        """Column ``j`` as int64, checked to be integral and in ``lo..hi-1``."""
        col = self.values[:, j]
        with np.errstate(invalid="ignore"):
            ci = col.astype(np.int64)
        bad = ci != col  # also catches NaN/inf and values beyond int64
        if bad.any():
            r = int(np.flatnonzero(bad)[0])
            self.fail(r, f"{what} must be an integer, got {_fmt(col[r])}")
        # one unsigned comparison checks lo <= ci < hi
        span = np.uint64(hi - lo) if hi is not None else np.uint64(2 ** 63)
        out = (ci - lo).view(np.uint64) >= span
        if out.any():
            r = int(np.flatnonzero(out)[0])
            rng = f"{lo}..{hi - 1}" if hi is not None else f">= {lo}"
            self.fail(r, f"{what} {int(ci[r])} out of range {rng}")
        return ci


def _fmt(x: float) -> str:
    return repr(float(x)) if not float(x).is_integer() else str(int(x))


def parse_rows(buf: bytes, *, path: str, first_line: int, ncols: tuple[int, ...],
               expected: str) -> Rows:
    """Parse ``buf`` (whole lines) as numeric rows with one of the allowed column counts.

    Parameters
    ----------
    buf : bytes
        The text, starting at a line boundary.
    path : str
        File name for error messages.
    first_line : int
        1-based line number of the first line of ``buf``.
    ncols : tuple of int
        Allowed numbers of columns (blank lines are skipped).
    expected : str
        Description of a row for messages, e.g. ``"'src dst prob'"``.

    Returns
    -------
    Rows

    Raises
    ------
    FormatError
        Naming the first line that is not a number or has the wrong number of columns.
    """
    n_lines = buf.count(b"\n") + (0 if buf.endswith(b"\n") or not buf else 1)
    if len(ncols) == 1 and n_lines:
        # fast path: numpy's C tokenizer (several times faster than np.fromstring); any
        # doubt (a bad token, a ragged or blank line, NaN) falls through to the careful
        # path below, which names the offending line
        try:
            vals = np.loadtxt(io.BytesIO(buf), dtype=np.float64, comments=None, ndmin=2)
        except ValueError:
            vals = None
        if (vals is not None and vals.shape == (n_lines, ncols[0])
                and not np.isnan(vals).any()):
            return Rows(vals, np.full(n_lines, ncols[0]),
                        first_line + np.arange(n_lines), path)
    marked = buf.replace(b"\n", b" nan\n")
    if buf and not buf.endswith(b"\n"):
        marked += b" nan"
    try:
        v = np.fromstring(marked, sep=" ") if marked else np.zeros(0)
    except ValueError:
        _locate_non_number(buf, path, first_line)
        raise FormatError("cannot parse numbers", path=path)  # pragma: no cover
    isn = np.isnan(v)
    ends = np.flatnonzero(isn)
    if len(ends) != n_lines:  # a literal 'nan' in the data
        _locate_non_number(buf, path, first_line, allow_nan=False)
    counts = np.diff(ends, prepend=-1) - 1
    nonblank = counts > 0
    ok = ~nonblank
    for c in ncols:
        ok |= counts == c
    if not ok.all():
        k = int(np.flatnonzero(~ok)[0])
        want = " or ".join(str(c) for c in ncols)
        raise FormatError(f"expected {want} columns {expected}, got {int(counts[k])}",
                          path=path, line=first_line + k)
    line_of_row = first_line + np.flatnonzero(nonblank)
    cnt = counts[nonblank]
    m = len(cnt)
    width = max(ncols)
    if m and (cnt == cnt[0]).all() and nonblank.all():
        values = v.reshape(m, cnt[0] + 1)[:, :cnt[0]]
        if cnt[0] < width:
            values = np.hstack([values, np.full((m, width - cnt[0]), np.nan)])
    else:
        data = v[~isn]
        values = np.full((m, width), np.nan)
        starts = np.cumsum(cnt) - cnt
        row_of = np.repeat(np.arange(m), cnt)
        col = np.arange(len(data)) - starts[row_of]
        values[row_of, col] = data
    return Rows(values, cnt, line_of_row, path)


def _py_number(tok: str) -> bool:
    try:
        x = float(tok)
    except ValueError:
        return False
    return not math.isnan(x)


def _locate_non_number(buf: bytes, path: str, first_line: int, allow_nan: bool = False):
    """Find and report the first token that is not a number (re-scan only on failure)."""
    pos = 0
    line = first_line
    while pos < len(buf):
        end = buf.find(b"\n", min(pos + _CHUNK, len(buf)))
        end = len(buf) if end < 0 else end + 1
        chunk = buf[pos:end]
        try:
            vals = np.fromstring(chunk, sep=" ") if chunk.strip() else np.zeros(0)
            chunk_ok = not np.isnan(vals).any()
        except ValueError:
            chunk_ok = False
        if not chunk_ok:
            for i, raw in enumerate(chunk.split(b"\n")):
                for tok in raw.split():
                    t = tok.decode("utf-8", "replace")
                    if not _py_number(t):
                        raise FormatError(f"expected a number, got {t!r}", path=path,
                                          line=line + i)
        line += chunk.count(b"\n")
        pos = end
    raise FormatError("cannot parse numbers", path=path)


def split_first_lines(data: bytes, k: int) -> tuple[list[str], bytes]:
    """The first ``k`` lines decoded, and the rest of the bytes."""
    lines = []
    pos = 0
    for _ in range(k):
        end = data.find(b"\n", pos)
        if end < 0:
            lines.append(data[pos:].decode("utf-8", "replace").rstrip("\r"))
            pos = len(data)
            break
        lines.append(data[pos:end].decode("utf-8", "replace").rstrip("\r"))
        pos = end + 1
    return lines, data[pos:]


def read_bytes(path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError:
        raise FormatError("no such file", path=str(path)) from None
    except IsADirectoryError:
        raise FormatError("is a directory, expected a file", path=str(path)) from None
    except OSError as e:
        raise FormatError(f"cannot read: {e.strerror}", path=str(path)) from None
