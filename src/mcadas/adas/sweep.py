"""Scenario sweeps: many scenarios, both systems, one CSV (the paper's evaluation, SPEC.md 7.4).

A sweep takes a list of scenarios ``(driver, v0, v1, x1)``, builds each model once per
(scenario, system) -- the human DTMC and/or the human + ADAS MDP -- checks every property on it
and writes one CSV row per (scenario, system, property)::

    driver,v0,v1,x1,system,property,value,lower,upper,states,transitions,choices,seconds,error,
    accuracy,build_seconds

The work runs in local worker processes (:class:`concurrent.futures.ProcessPoolExecutor`, the
tables loaded once per worker by an initializer) or on an existing Dask cluster.  Rows are
written by the calling process as each scenario finishes, all rows of a scenario in one
``write`` followed by ``fsync``; ``resume=True`` skips the scenarios whose rows are all in the
file already (a truncated last line left by a kill is dropped, and so are the rows of any
scenario that is not complete), so an interrupted sweep loses nothing that had finished and
duplicates nothing.  A scenario that fails (bad parameters, a model that cannot be built, a
property that cannot be checked) gives rows with an ``error`` and the sweep goes on.

>>> from mcadas.adas.sweep import parse_axis, parse_drivers, grid_scenarios
>>> parse_axis("20:24:2"), parse_axis("15,17"), parse_drivers("all")
([20, 22, 24], [15, 17], [1, 2, 3])
>>> grid_scenarios([2], [25], [15, 16], [50])
[(2, 25, 15, 50), (2, 25, 16, 50)]
"""

from __future__ import annotations

import csv
import io
import math
import os
import re
import sys
import time
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .._atomic import atomic_write
from .._display import MAX_ROWS, html_table, pandas_or_error
from ..errors import UserError

__all__ = ["COLUMNS", "SYSTEMS", "DEFAULT_T", "SweepError", "parse_axis", "parse_drivers",
           "grid_scenarios", "sample_scenarios", "read_scenarios", "default_properties",
           "resolve_properties", "classify_property", "run_sweep", "read_results", "to_array",
           "to_dataframe", "SweepResults"]

#: columns of the sweep CSV, in order
COLUMNS = ("driver", "v0", "v1", "x1", "system", "property", "value", "lower", "upper",
           "states", "transitions", "choices", "seconds", "error", "accuracy", "build_seconds")
#: the two systems: the human DTMC and the human + ADAS MDP
SYSTEMS = ("human", "adas")
#: liveness deadlines of the paper's evaluation (``F x=500 & t<T``)
DEFAULT_T = tuple(range(16, 27))
_KEY = ("driver", "v0", "v1", "x1")


class SweepError(UserError, ValueError):
    """Bad sweep input: an axis, a driver list, a scenario file, a property list, an output."""


# --------------------------------------------------------------------------- scenarios
def parse_axis(text, *, name: str = "value") -> list[int]:
    """Integer values from ``"a:b"`` (both ends included), ``"a:b:step"``, ``"a,b,c"`` or ``"a"``.

    Lists and ranges can be mixed (``"15,20:22"``); an int or a sequence of ints is returned as
    a list.  Duplicates are removed, the order is kept.
    """
    if isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        return [int(text)]
    if isinstance(text, (list, tuple, range)):
        return _unique(int(v) for v in text)
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            bits = [int(b) for b in part.split(":")]
        except ValueError:
            raise SweepError(f"{name}: expected integers as 'a', 'a:b', 'a:b:step' or "
                             f"'a,b,c', got {text!r}") from None
        if len(bits) == 1:
            out.append(bits[0])
        elif len(bits) in (2, 3):
            a, b = bits[0], bits[1]
            step = bits[2] if len(bits) == 3 else 1
            if step <= 0 or b < a:
                raise SweepError(f"{name}: range {part!r} is empty (need a <= b and step >= 1)")
            out.extend(range(a, b + 1, step))
        else:
            raise SweepError(f"{name}: too many ':' in {part!r}")
    if not out:
        raise SweepError(f"{name}: no values in {text!r}")
    return _unique(out)


def _unique(values: Iterable[int]) -> list[int]:
    seen, out = set(), []
    for v in values:
        if v not in seen:
            seen.add(v)
            out.append(v)
    return out


def parse_drivers(text) -> list[int]:
    """Driver types from ``"all"``, names (``aggressive,average``), numbers (``1,3``), ``1:2``."""
    from .tables import DRIVERS

    if text is None:
        return [1, 2, 3]
    if isinstance(text, (int, np.integer)) and not isinstance(text, bool):
        text = str(int(text))
    if isinstance(text, (list, tuple)):
        text = ",".join(str(t) for t in text)
    out = []
    for part in str(text).split(","):
        p = part.strip().lower()
        if not p:
            continue
        if p == "all":
            out.extend([1, 2, 3])
        elif p in DRIVERS:
            out.append(DRIVERS[p])
        else:
            try:
                vals = parse_axis(p, name="driver")
            except SweepError:
                raise SweepError(f"unknown driver {part.strip()!r}; use all, "
                                 f"{', '.join(DRIVERS)} or 1..3") from None
            for v in vals:
                if v not in (1, 2, 3):
                    raise SweepError(f"driver type must be 1, 2 or 3, got {v}")
            out.extend(vals)
    if not out:
        raise SweepError(f"no drivers in {text!r}")
    return _unique(out)


def grid_scenarios(drivers, v0, v1, x1) -> list[tuple]:
    """Every combination, driver-major: ``[(driver, v0, v1, x1), ...]``.

    Each argument is anything :func:`parse_axis` (``drivers``: :func:`parse_drivers`) accepts.
    """
    ds = parse_drivers(drivers)
    a, b, c = (parse_axis(v0, name="v0"), parse_axis(v1, name="v1"),
               parse_axis(x1, name="x1"))
    return [(d, p, q, r) for d in ds for p in a for q in b for r in c]


def sample_scenarios(n: int, *, seed: int | None = 0, drivers="all", v0="15:34", v1="15:34",
                     x1="10:80") -> list[tuple]:
    """``n`` random (v0, v1, x1) triples, each run for every driver in ``drivers``.

    Each coordinate is drawn uniformly from its value set (the defaults are SPEC.md 7.4's
    ``v0, v1 ~ U{15..34}``, ``x1 ~ U{10..80}``); triples are distinct (a repeated draw is
    drawn again, as the original sampler skipped scenarios it had already run).  The same
    ``seed`` gives the same scenarios.
    """
    n = int(n)
    if n < 0:
        raise SweepError(f"--sample must be >= 0, got {n}")
    ds = parse_drivers(drivers)
    axes = [np.asarray(parse_axis(v, name=k)) for k, v in (("v0", v0), ("v1", v1), ("x1", x1))]
    space = int(np.prod([len(a) for a in axes]))
    if n > space:
        raise SweepError(f"cannot draw {n} distinct scenarios from {space} combinations")
    rng = np.random.default_rng(seed)
    seen, triples = set(), []
    while len(triples) < n:
        t = tuple(int(a[rng.integers(len(a))]) for a in axes)
        if t not in seen:
            seen.add(t)
            triples.append(t)
    return [(d, *t) for t in triples for d in ds]


_ALIASES = {"driver": ("driver", "driver_type", "type_driver", "type"), "v0": ("v0", "v"),
            "v1": ("v1",), "x1": ("x1", "x1_0")}


def read_scenarios(path) -> list[tuple]:
    """Scenarios from a CSV with columns ``driver,v0,v1,x1`` (any order, other columns ignored).

    The reference file's names ``v0,v1,x1_0,driver_type`` work too, so
    ``reference_values/box_plots_48_scenarios.csv`` can be rerun as it is.  Without a driver
    column every scenario is run for the three driver types.  Repeated rows are kept once.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise SweepError(f"cannot read scenarios file {path}: {e.strerror or e}") from None
    reader = csv.DictReader(io.StringIO(text))
    fields = {f.strip().lower(): f for f in (reader.fieldnames or [])}
    col = {}
    for key, names in _ALIASES.items():
        for n in names:
            if n in fields:
                col[key] = fields[n]
                break
    missing = [k for k in ("v0", "v1", "x1") if k not in col]
    if missing:
        raise SweepError(f"{path}: needs columns driver,v0,v1,x1 (or v0,v1,x1_0,driver_type); "
                         f"missing {', '.join(missing)} (found {', '.join(fields) or 'none'})")
    out = []
    for i, row in enumerate(reader, start=2):
        vals = [_scalar((row.get(col[k]) or "").strip()) for k in ("v0", "v1", "x1")]
        if "driver" in col:
            out.append((_driver_value((row.get(col["driver"]) or "").strip()), *vals))
        else:
            out.extend((d, *vals) for d in (1, 2, 3))
    seen, uniq = set(), []
    for s in out:
        if s not in seen:
            seen.add(s)
            uniq.append(s)
    if not uniq:
        raise SweepError(f"{path}: no scenarios")
    return uniq


def _scalar(v):
    """An int when ``v`` is integral text/number, else the value as it is (validated later)."""
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return int(v)
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, str):
        s = v.strip()
        try:
            return int(s)
        except ValueError:
            try:
                f = float(s)
                return int(f) if f.is_integer() else f
            except ValueError:
                return s
    return v


def _driver_value(v):
    from .tables import DRIVERS

    if isinstance(v, str) and v.strip().lower() in DRIVERS:
        return DRIVERS[v.strip().lower()]
    return _scalar(v)


def _key(s) -> tuple[str, str, str, str]:
    """The resume key of a scenario (or CSV row): its four fields as canonical text."""
    if isinstance(s, dict):
        s = tuple(s[k] for k in _KEY)
    return (str(_driver_value(s[0])),) + tuple(str(_scalar(v)) for v in s[1:4])


# --------------------------------------------------------------------------- properties
_NAMED = ("safety", "liveness", "end", "default", "liveness-conditional", "liveness-safest",
          "conditional-liveness", "paper-liveness")


def default_properties(system: str, T: Iterable[int] = DEFAULT_T) -> list[str]:
    """The paper's properties for ``system``.

    human: ``P=? [F crash]``, ``P=? [F x=500 & t<T]`` for each ``T`` and ``P=? [F x=500]`` (the
    denominator of the conditional liveness ratio); adas: ``Pmin=? [F crash]`` and
    ``Pmax=? [F x=500 & t<T]``.
    """
    from ..pctl import parse_property

    names = ["safety", "liveness:" + ",".join(str(t) for t in T)]
    if system == "human":
        names.append("end")
    return [str(parse_property(t)) for t in _named(names, system)]


def _op(system: str, kind: str) -> str:
    if system == "human":
        return "P"
    return "Pmin" if kind == "safety" else "Pmax"


def _named(names: Sequence[str], system: str) -> list[str]:
    out = []
    for name in names:
        base, _, arg = name.strip().partition(":")
        base = base.strip().lower()
        if base == "default":
            out.extend(default_properties(system))
        elif base == "safety":
            out.append(f"{_op(system, 'safety')}=? [F crash]")
        elif base == "end":
            out.append(f"{_op(system, 'end')}=? [F x=500]")
        elif base == "liveness":
            ts = parse_axis(arg, name="liveness T") if arg.strip() else list(DEFAULT_T)
            out.extend(f"{_op(system, 'live')}=? [F x=500 & t<{t}]" for t in ts)
        elif base in ("liveness-conditional", "liveness-safest", "conditional-liveness",
                      "paper-liveness"):
            from .properties import property_text

            ts = parse_axis(arg, name=f"{base} T") if arg.strip() else [21]
            out.extend(property_text(f"{base}:{t}", system=system) for t in ts)
        else:
            raise SweepError(f"unknown property name {name!r}; use safety, liveness, "
                             f"liveness:T (e.g. liveness:21 or liveness:16:26), end or default, "
                             f"or give a PCTL file")
    return out


def _looks_named(text: str) -> bool:
    parts = _split_names(text)
    return bool(parts) and all(p.split(":")[0].strip().lower() in _NAMED for p in parts)


def _split_names(text: str) -> list[str]:
    """``"safety,liveness:16:20,end"`` -> names; a comma followed by a digit continues a list."""
    out: list[str] = []
    for part in text.split(","):
        p = part.strip()
        if not p:
            continue
        if out and p[0].isdigit():
            out[-1] += "," + p
        else:
            out.append(p)
    return out


def resolve_properties(spec=None, *, systems: Sequence[str] = SYSTEMS) -> dict[str, list[str]]:
    """The property texts to check, per system.

    ``spec`` is ``None`` (the defaults, :func:`default_properties`), a path to a PCTL file (both
    systems get the same properties; constants ``length`` = 500 and ``max_time`` = the system's
    horizon are supplied when the file leaves them undefined; on the human chain ``Pmin=?`` and
    ``Pmax=?`` mean ``P=?``), a string of names (``"safety,liveness:21,end"``), inline PCTL
    text, or a list whose items are names or PCTL texts.
    """
    from ..pctl import parse_properties, parse_property
    from .scenario import ADAS_HORIZON, DEFAULT_LENGTH, HUMAN_HORIZON

    horizons = {"human": HUMAN_HORIZON, "adas": ADAS_HORIZON}
    out: dict[str, list[str]] = {}
    for system in systems:
        if system not in SYSTEMS:
            raise SweepError(f"system must be 'human' or 'adas', got {system!r}")
        if spec is None:
            texts = default_properties(system)
        elif isinstance(spec, (str, os.PathLike)) and _is_file(spec):
            text = Path(spec).read_text()
            try:
                pf = parse_properties(text, source=str(spec))
                consts = {"length": DEFAULT_LENGTH, "max_time": horizons[system]}
                consts.update(pf.constant_values())
                pf = pf.substitute(consts)
            except UserError as e:
                raise SweepError(f"{spec}: {e}") from None
            texts = [str(p.node) for p in pf.properties]
            if not texts:
                raise SweepError(f"{spec}: no properties")
        elif isinstance(spec, str):
            if _looks_named(spec):
                texts = _named(_split_names(spec), system)
            else:  # inline PCTL text, e.g. "Pmin=? [F crash]; Pmax=? [F x=500]"
                try:
                    pf = parse_properties(spec).substitute(
                        {"length": DEFAULT_LENGTH, "max_time": horizons[system]})
                    texts = [str(p.node) for p in pf.properties]
                except UserError:
                    texts = []
                if not all(re.match(r"(filter\(|multilex\(|[PRST](min|max)?\s*[=<>{\[])", t)
                           for t in texts):
                    texts = []      # a bare word parses as a label, not as a query
                if not texts:
                    raise SweepError(f"--properties {spec!r}: not a file, not PCTL and not a "
                                     f"list of names (safety, liveness, liveness:T, end, "
                                     f"default)")
        else:
            texts = []
            for item in spec:
                item = str(item)
                if _looks_named(item):
                    texts.extend(_named(_split_names(item), system))
                else:
                    texts.append(item)
        norm = []
        for t in texts:
            try:
                norm.append(str(parse_property(t)))
            except UserError as e:
                raise SweepError(f"property {t!r}: {e}") from None
        out[system] = _unique(norm)
    return out


def _is_file(p) -> bool:
    try:
        return Path(p).is_file()
    except (OSError, ValueError):
        return False


_RE_OP = r"P(?:min|max)?=\?\["
_RE_END = r"x=(?:500|length)"


def classify_property(text: str):
    """``("safety", None)``, ``("liveness", T)``, ``("end", None)``, ``("conditional", T)`` or
    ``None`` for a property text (spaces and the min/max of the operator do not matter)."""
    s = re.sub(r"\s+", "", str(text)).replace("(", "").replace(")", "")
    if re.fullmatch(_RE_OP + r"Fcrash(?:ed)?\]", s):
        return ("safety", None)
    m = re.fullmatch(_RE_OP + rf"F{_RE_END}&t<(\d+)\]", s)
    if m:
        return ("liveness", int(m.group(1)))
    m = re.fullmatch(_RE_OP + rf"F{_RE_END}&t<(\d+)\|\|F{_RE_END}\]", s)
    if m:
        return ("conditional", int(m.group(1)))
    if re.fullmatch(_RE_OP + rf"F{_RE_END}\]", s):
        return ("end", None)
    return None


# --------------------------------------------------------------------------- one scenario
_WORKER: dict = {}


def _load_tables(spec, progress=False):
    from . import get_tables
    from .tables import Tables

    if isinstance(spec, Tables):
        return spec
    return get_tables(None if spec is None else spec, progress=progress)


def _die_with_parent() -> None:
    """Linux: a worker gets SIGTERM when the sweep process dies (even by SIGKILL)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _init_worker(tables_spec, human_spec) -> None:
    """ProcessPoolExecutor initializer: load the tables once per worker process."""
    _die_with_parent()
    _WORKER["tables"] = _load_tables(tables_spec)
    _WORKER["human"] = (_WORKER["tables"] if human_spec is _SAME
                        else _load_tables(human_spec))


_SAME = "__same__"


def _run_in_worker(task):
    return _run_scenario(task, _WORKER["tables"], _WORKER["human"])


def _run_with_tables(task, tables, human_tables):
    """Dask task: the tables arrive as scattered data."""
    return _run_scenario(task, tables, human_tables)


def _err_text(e: BaseException) -> str:
    msg = " ".join(str(e).split())
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def _base_row(scen, system, prop) -> dict:
    return {"driver": _driver_value(scen[0]), "v0": _scalar(scen[1]), "v1": _scalar(scen[2]),
            "x1": _scalar(scen[3]), "system": system, "property": prop, "value": None,
            "lower": None, "upper": None, "states": None, "transitions": None,
            "choices": None, "seconds": None, "error": "", "accuracy": "",
            "build_seconds": None}


def _run_scenario(task, tables, human_tables) -> tuple[int, list[dict]]:
    """Build each system's model once and check all its properties: ``(index, rows)``."""
    from ..api import check_many
    from .assist import Interventions, build_adas_mdp
    from .driver import build_human_dtmc
    from .scenario import Scenario

    index, scen, props, gamma = task
    rows = []
    scenario = None
    try:
        scenario = Scenario(*scen)
    except Exception as e:  # noqa: BLE001 - recorded in the output
        err = _err_text(e)
    for system, texts in props.items():
        model, build_err, build_s = None, None, None
        if scenario is None:
            build_err = err
        else:
            t0 = time.perf_counter()
            try:
                if system == "human":
                    model = build_human_dtmc(scenario, human_tables)
                else:
                    model = build_adas_mdp(scenario, tables, Interventions(gamma=gamma))
            except Exception as e:  # noqa: BLE001
                build_err = _err_text(e)
            build_s = time.perf_counter() - t0
        results = [None] * len(texts)
        if model is not None:
            # one call for all properties: reachability deadlines share one backward pass
            results = check_many(model, texts, errors="return",
                                 constants={"length": scenario.length,
                                            "max_time": scenario.horizon_for(system)})
        for text, r in zip(texts, results):
            row = _base_row(scen, system, text)
            row["build_seconds"] = build_s
            if model is None:
                row["error"] = build_err
                rows.append(row)
                continue
            row["states"] = int(model.n_states)
            row["transitions"] = int(model.n_transitions)
            row["choices"] = int(getattr(model, "n_choices", model.n_states))
            try:
                if isinstance(r, Exception):
                    raise r
                v = r.value
                if isinstance(v, (bool, np.bool_)):
                    row["value"] = bool(v)
                else:
                    row["value"] = float(v)
                    lo, hi = r.value_lower, r.value_upper
                    row["lower"] = None if lo is None else float(lo)
                    row["upper"] = None if hi is None else float(hi)
                row["accuracy"] = r.accuracy
            except Exception as e:  # noqa: BLE001
                row["error"] = _err_text(e)
            row["seconds"] = None if isinstance(r, Exception) else r.time_s
            rows.append(row)
    return index, rows


# --------------------------------------------------------------------------- CSV
def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


def _encode(rows: Sequence[dict], header: bool = False) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    if header:
        w.writerow(COLUMNS)
    for r in rows:
        w.writerow([_fmt(r.get(c)) for c in COLUMNS])
    return buf.getvalue().encode()


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
    os.fsync(fd)


_INT_COLS = ("states", "transitions", "choices")
_FLOAT_COLS = ("lower", "upper", "seconds", "build_seconds")


def _parse_row(raw: dict) -> dict:
    r = {c: raw.get(c, "") for c in COLUMNS}
    for c in ("driver", "v0", "v1", "x1"):
        r[c] = _scalar(r[c])
    v = r["value"]
    r["value"] = (None if v == "" else True if v == "true" else False if v == "false"
                  else float(v))
    for c in _INT_COLS:
        r[c] = int(r[c]) if r[c] not in ("", None) else None
    for c in _FLOAT_COLS:
        r[c] = float(r[c]) if r[c] not in ("", None) else None
    r["error"] = r["error"] or ""
    r["accuracy"] = r["accuracy"] or ""
    return r


def _read_raw(path: Path, *, role: str = "input") -> tuple[list[dict], bool]:
    """Rows of a sweep CSV and whether a partial trailing line was dropped.

    ``role`` says what the file is to the user (``"input"``: results to read, ``"output"``:
    the file a resumed sweep appends to), so the error names it correctly.
    """
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise SweepError(f"{path}: no such file (expected sweep results written by "
                         f"mcadas adas sweep -o {path.name})") from None
    except IsADirectoryError:
        raise SweepError(f"{path}: is a directory, expected a sweep CSV file") from None
    except OSError as e:
        raise SweepError(f"{path}: cannot read ({e.strerror or e})") from None
    partial = bool(data) and not data.endswith(b"\n")
    if partial:
        cut = data.rfind(b"\n")
        data = data[:cut + 1] if cut >= 0 else b""
    text = data.decode("utf-8", errors="replace")
    if not text.strip():
        return [], partial
    reader = csv.DictReader(io.StringIO(text))
    got = tuple(reader.fieldnames or ())
    need = COLUMNS[:14]
    if got[:len(need)] != need:
        first = ",".join(got)
        if len(first) > 60:
            first = first[:57] + "..."
        if role == "output":
            raise SweepError(f"{path}: exists and is not a sweep CSV (first line {first!r}); "
                             f"choose another output file")
        raise SweepError(f"{path}: not a sweep CSV (first line {first!r}); expected the "
                         f"results of mcadas adas sweep (header {','.join(COLUMNS[:4])},...)")
    rows = []
    for raw in reader:
        try:
            rows.append(_parse_row(raw))
        except (ValueError, TypeError):
            partial = True  # a damaged row: treat like a truncated one
    return rows, partial


def read_results(path, *, as_: str = "rows"):
    """Read a sweep CSV back (a truncated last line is ignored).

    ``as_`` is ``"rows"`` (a :class:`SweepResults`, a list of dicts), ``"array"``
    (structured numpy array) or ``"dataframe"`` (pandas, if installed).
    """
    rows, _ = _read_raw(Path(path))
    return _convert(rows, as_)


def to_array(rows: Sequence[dict]) -> np.ndarray:
    """The rows as a structured numpy array (missing numbers are NaN / -1)."""
    dt = [("driver", "i8"), ("v0", "i8"), ("v1", "i8"), ("x1", "i8"), ("system", "U5"),
          ("property", "U120"), ("value", "f8"), ("lower", "f8"), ("upper", "f8"),
          ("states", "i8"), ("transitions", "i8"), ("choices", "i8"), ("seconds", "f8"),
          ("error", "U200"), ("accuracy", "U10"), ("build_seconds", "f8")]
    out = np.zeros(len(rows), dtype=dt)
    for i, r in enumerate(rows):
        for name, kind in dt:
            v = r.get(name)
            if kind == "f8":
                out[name][i] = np.nan if v is None else float(v)
            elif kind == "i8":
                out[name][i] = v if isinstance(v, (int, np.integer)) else -1
            else:
                out[name][i] = "" if v is None else str(v)
    return out


def to_dataframe(rows: Sequence[dict]):
    """The rows as a pandas DataFrame (pandas must be installed; it is not a dependency:
    without it this raises :class:`~mcadas.errors.MissingDependencyError`, an ImportError)."""
    pd = pandas_or_error("a sweep as a DataFrame (to_pandas(), as_='dataframe')")
    return pd.DataFrame(list(rows), columns=list(COLUMNS))


class SweepResults(list):
    """The rows of a sweep (a ``list`` of dicts, one per scenario, system and property) with
    conversions and a short display: :meth:`to_pandas`, :meth:`to_array`, a one-line repr and
    a bounded HTML table in notebooks."""

    __slots__ = ()

    def to_pandas(self):
        """The rows as a pandas DataFrame with the CSV's columns (pandas is optional)."""
        return to_dataframe(self)

    def to_array(self) -> np.ndarray:
        """The rows as a structured numpy array (see :func:`to_array`)."""
        return to_array(self)

    @property
    def failed(self) -> list[dict]:
        """The rows whose ``error`` column is set."""
        return [r for r in self if r.get("error")]

    def _counts(self) -> str:
        scen = len({_key(r) for r in self})
        return f"{len(self)} rows, {scen} scenario(s), {len(self.failed)} failed"

    def __repr__(self) -> str:
        return f"SweepResults({self._counts()})"

    def _repr_html_(self) -> str:
        keys = ["driver", "v0", "v1", "x1", "system", "property", "value", "lower", "upper",
                "accuracy", "error"]
        rows = [[r.get(k) if r.get(k) is not None else "" for k in keys]
                for r in self[:MAX_ROWS]]
        return html_table(rows, header=keys, total=len(self),
                          caption=f"Sweep: {self._counts()}")


def _convert(rows, as_):
    if as_ in ("rows", "records", None):
        return SweepResults(rows)
    if as_ == "array":
        return to_array(rows)
    if as_ in ("dataframe", "pandas"):
        return to_dataframe(rows)
    raise SweepError(f"as_ must be 'rows', 'array' or 'dataframe', got {as_!r}")


# --------------------------------------------------------------------------- the runner
def _expected(props: dict[str, list[str]]) -> set[tuple[str, str]]:
    return {(s, p) for s, ps in props.items() for p in ps}


def _prepare_output(path: Path, resume: bool, overwrite: bool, wanted: dict, expected: set):
    """Existing complete rows by scenario key; rewrites the file when something is dropped."""
    done: dict[tuple, list[dict]] = {}
    if not path.exists() or path.stat().st_size == 0:
        _atomic_write(path, _encode([], header=True))
        return done
    if not resume:
        if not overwrite:
            raise SweepError(f"{path} exists; use resume to continue it or overwrite to "
                             f"replace it (--resume / --overwrite)")
        _atomic_write(path, _encode([], header=True))
        return done
    rows, partial = _read_raw(path, role="output")
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(_key(r), []).append(r)
    keep, dropped = [], partial
    for k, rs in groups.items():
        have = {(r["system"], r["property"]) for r in rs}
        if k in wanted and not expected <= have:
            dropped = True          # incomplete: its rows go, the scenario runs again
            continue
        if k in wanted:
            # keep one row per (system, property); drop exact repeats if any
            seen, uniq = set(), []
            for r in rs:
                sp = (r["system"], r["property"])
                if sp in seen:
                    dropped = True
                    continue
                seen.add(sp)
                uniq.append(r)
            rs = uniq
            done[k] = rs
        keep.extend(rs)
    if dropped:
        _atomic_write(path, _encode(keep, header=True))
    return done


def _atomic_write(path: Path, data: bytes) -> None:
    atomic_write(path, data, mkdir=True)


def run_sweep(scenarios: Iterable, *, systems: Sequence[str] | str = "both", properties=None,
              tables=None, human_tables=None, gamma: float = 0.1, output=None,
              resume: bool = False, overwrite: bool = False, workers: int | None = None,
              client=None, progress=None, label: str = "sweep", as_: str = "rows"):
    """Run a sweep and return one row per (scenario, system, property).

    Parameters
    ----------
    scenarios : iterable of (driver, v0, v1, x1)
        From :func:`grid_scenarios`, :func:`sample_scenarios`, :func:`read_scenarios` or by
        hand.  Invalid values are not rejected here: they give rows with an ``error``.
    systems : "both", "human", "adas" or a sequence of them
    properties : None, path, names or list
        See :func:`resolve_properties` (default: the paper's safety and liveness properties).
    tables : Tables, directory or None
        Tables for the ADAS MDP (and the human chain, through the C1 rows, unless
        ``human_tables`` is given); ``None`` = mcadas's simulated, cached tables
        (:func:`mcadas.adas.get_tables`).
    human_tables : Tables, directory or None
        Tables for the human DTMC when they differ (e.g. ``tables/human_final``).
    gamma : float
        Probability that the driver follows a passive suggestion (``Interventions(gamma=...)``).
    output : path, optional
        CSV file; each finished scenario's rows are appended in one write and fsynced.
    resume : bool
        Keep the complete scenarios already in ``output`` and run only the others.
    overwrite : bool
        Replace an existing ``output`` (otherwise an existing file without ``resume`` is an
        error).
    workers : int, optional
        Local worker processes (default: the number of cores); ``1`` runs in this process.
    client : dask.distributed.Client or str, optional
        Run on a Dask cluster instead (a scheduler address such as ``tcp://host:8786`` is
        connected to and closed afterwards).
    progress : {"auto", "bar", "log", "none"}, bool or None
        Progress on stderr (:mod:`mcadas.progress`): default a bar on a terminal and a plain
        line about every 10 s elsewhere (logs, CI).
    label : str
        The phase named on each progress line (default ``"sweep"``).
    as_ : "rows", "array" or "dataframe"

    Returns
    -------
    SweepResults (a list of dicts with to_pandas(); or a structured array / DataFrame), in
    the order of ``scenarios``.
    """
    from ..progress import Progress

    if isinstance(systems, str):
        systems = SYSTEMS if systems == "both" else (systems,)
    systems = tuple(systems)
    for s in systems:
        if s not in SYSTEMS:
            raise SweepError(f"system must be 'human', 'adas' or 'both', got {s!r}")
    props = resolve_properties(properties, systems=systems)
    expected = _expected(props)
    scen_list, seen = [], set()
    for s in scenarios:
        s = tuple(s)
        if len(s) != 4:
            raise SweepError(f"a scenario is (driver, v0, v1, x1), got {s!r}")
        k = _key(s)
        if k not in seen:
            seen.add(k)
            scen_list.append(s)
    wanted = {_key(s): i for i, s in enumerate(scen_list)}

    out_path = Path(output) if output is not None else None
    done: dict[tuple, list[dict]] = {}
    if out_path is not None:
        done = _prepare_output(out_path, resume, overwrite, wanted, expected)
    results: dict[int, list[dict]] = {}
    for k, rs in done.items():
        results[wanted[k]] = [r for r in rs if (r["system"], r["property"]) in expected]
    tasks = [(i, s, props, float(gamma)) for i, s in enumerate(scen_list) if i not in results]

    fd = None
    if out_path is not None:
        fd = os.open(out_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def emit(index, rows):
        results[index] = rows
        if fd is not None:
            _write_all(fd, _encode(rows))
        bar.update(1)

    if tasks and tables is None:   # simulated tables: their first use is long work too
        tables = _load_tables(None, progress=progress)
    try:
        with Progress(len(tasks), label, mode=progress, unit="scenarios") as bar:
            if not tasks:
                pass
            elif client is not None:
                _run_dask(tasks, client, tables, human_tables, emit)
            else:
                n = (os.cpu_count() or 1) if workers is None else int(workers)
                if n < 1:
                    raise SweepError(f"workers must be >= 1, got {workers}")
                _run_local(tasks, min(n, len(tasks)), tables, human_tables, emit)
    finally:
        if fd is not None:
            os.close(fd)
    ordered = [r for i in sorted(results) for r in results[i]]
    return _convert(ordered, as_)


def _specs(tables, human_tables):
    """Resolve ``None`` (simulated tables) once here so the cache is filled before workers."""
    t = _load_tables(tables) if tables is None else tables
    h = _SAME if human_tables is None else human_tables
    return t, h


def _failed(task, e) -> list[dict]:
    index, scen, props, _ = task
    return [dict(_base_row(scen, s, p), error=_err_text(e)) for s, ps in props.items()
            for p in ps]


def _run_local(tasks, n, tables, human_tables, emit) -> None:
    t, h = _specs(tables, human_tables)
    if n <= 1:
        tt = _load_tables(t)
        hh = tt if h is _SAME else _load_tables(h)
        for task in tasks:
            emit(*_run_scenario(task, tt, hh))
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=n, initializer=_init_worker, initargs=(t, h))
    try:
        futs = {pool.submit(_run_in_worker, task): task for task in tasks}
        for fut in as_completed(futs):
            try:
                result = fut.result()
            except BrokenProcessPool as e:
                raise SweepError(f"a worker process died ({e}); the finished scenarios are "
                                 f"saved, run again with resume to continue") from None
            except Exception as e:  # noqa: BLE001 - could not run this task: record it
                task = futs[fut]
                result = (task[0], _failed(task, e))
            emit(*result)
    except BaseException:
        # interrupted: do not wait for queued work; running workers are stopped
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _run_dask(tasks, client, tables, human_tables, emit) -> None:
    try:
        from dask.distributed import Client, as_completed
        from distributed.scheduler import KilledWorker
    except ImportError:
        raise SweepError("running on Dask needs the 'dist' extra: pip install "
                         "'mcadas[dist]' (dask[distributed])") from None
    own = isinstance(client, str)
    if own:
        try:
            client = Client(client, timeout=30)
        except OSError as e:
            raise SweepError(f"cannot connect to the Dask scheduler: {e}") from None
    try:
        t = _load_tables(tables)
        h = t if human_tables is None else _load_tables(human_tables)
        tf = client.scatter(t, broadcast=True)
        hf = tf if human_tables is None else client.scatter(h, broadcast=True)
        bykey = {}
        for task in tasks:
            f = client.submit(_run_with_tables, task, tf, hf, pure=False)
            bykey[f.key] = (f, task)
        try:
            for fut in as_completed([f for f, _ in bykey.values()]):
                task = bykey.pop(fut.key)[1]
                try:
                    result = fut.result()
                except KilledWorker as e:
                    raise SweepError(f"Dask workers died running a scenario ({e}); the "
                                     f"finished scenarios are saved, run again with resume "
                                     f"to continue") from None
                except Exception as e:  # noqa: BLE001 - could not run this task: record it
                    result = (task[0], _failed(task, e))
                emit(*result)
                fut.release()
        except BaseException:
            client.cancel([f for f, _ in bykey.values()])
            raise
    finally:
        if own:
            client.close()

