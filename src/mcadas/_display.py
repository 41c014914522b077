"""Small, bounded displays for notebooks: HTML tables and short lists (standard library only).

Every ``_repr_html_`` of mcadas (models, results, schedulers, policies, sweep results) is built
from :func:`html_table`, which shows at most ``max_rows`` rows, so a display stays the same
small size whatever the size of the model behind it.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterable, Sequence

#: the most rows any notebook table of mcadas shows
MAX_ROWS = 12
#: the most items :func:`short_list` writes out
MAX_ITEMS = 8
#: the longest text one cell shows
MAX_CELL = 120


def clip(text: object, limit: int = MAX_CELL) -> str:
    """``text`` as str, cut to ``limit`` characters (with an ellipsis)."""
    s = str(text)
    return s if len(s) <= limit else s[:limit - 1] + "\u2026"


def fmt_number(v) -> str:
    """A number for display: ints as they are, floats with 10 significant digits."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "true" if v else "false"
    if hasattr(v, "item") and not isinstance(v, (list, tuple, dict)):
        v = v.item()
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return f"{v:.10g}"
    return clip(v)


def short_list(items: Iterable[object], limit: int = MAX_ITEMS, *,
               total: int | None = None) -> str:
    """``a, b, c, ... (+17 more)``: at most ``limit`` items written out.  ``total`` is the
    number of items there are, when only the first ones are passed."""
    items = list(items)
    total = len(items) if total is None else int(total)
    head = ", ".join(clip(i, 40) for i in items[:limit])
    if total > min(limit, len(items)):
        head += f", \u2026 (+{total - min(limit, len(items))} more)"
    return head


def html_table(rows: Sequence[Sequence[object]], *, header: Sequence[str] | None = None,
               caption: str | None = None, total: int | None = None,
               max_rows: int = MAX_ROWS) -> str:
    """An HTML table of at most ``max_rows`` rows (cells escaped and clipped).

    ``total`` is the number of rows the full table has (default ``len(rows)``); when more
    rows exist than are shown, a last line says how many were left out.  Callers pass only
    the rows they show (at most ``max_rows``), so nothing large is ever formatted.
    """
    total = len(rows) if total is None else int(total)
    shown = list(rows)[:max_rows]
    out = ["<table>"]
    if caption:
        out.append(f"<caption style=\"text-align:left\"><b>{html.escape(clip(caption))}"
                   f"</b></caption>")
    if header:
        out.append("<thead><tr>" + "".join(f"<th>{html.escape(clip(h, 40))}</th>"
                                           for h in header) + "</tr></thead>")
    out.append("<tbody>")
    for row in shown:
        cells = []
        for i, c in enumerate(row):
            tag = "th" if header is None and i == 0 else "td"
            text = c if isinstance(c, str) else fmt_number(c)
            cells.append(f"<{tag} style=\"text-align:left\">{html.escape(clip(text))}</{tag}>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    if total > len(shown):
        width = len(header) if header else max((len(r) for r in shown), default=1)
        out.append(f"<tr><td colspan=\"{width}\"><i>\u2026 {total - len(shown)} more "
                   f"row(s) not shown</i></td></tr>")
    out.append("</tbody></table>")
    return "".join(out)


def pandas_or_error(what: str):
    """``import pandas``, or a :class:`~mcadas.errors.MissingDependencyError` (an
    ``ImportError``) that says how to get it."""
    try:
        import pandas
    except ImportError:
        from .errors import MissingDependencyError
        raise MissingDependencyError(f"{what} needs pandas, which is not installed (it is "
                                     f"optional, not a dependency of mcadas): pip install "
                                     f"pandas", package="pandas") from None
    return pandas
