"""Where the scenarios of a sweep run: in this process, in local worker processes
(:class:`concurrent.futures.ProcessPoolExecutor`, the tables loaded once per worker by an
initializer) or on a Dask cluster; and what one scenario does (build each system's model once,
check all its properties through the public API, one row per property).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..models.model import Dtmc, Mdp
from ..results import CheckResult
from .scenario_sets import SweepError, _driver_value, _scalar
from .sweepfile import SweepRow

#: one scenario's work: (index, (driver, v0, v1, x1) as the user gave them (Scenario
#: validates them; an invalid one gives rows with an error), {system: property texts},
#: gamma, road length, robust bounds (None, or {"confidence", "correction", "properties":
#: {system: texts with bounds}; a system missing = all its P queries}))
Task = tuple[int, tuple[Any, Any, Any, Any], dict[str, list[str]], float, int,
             dict[str, Any] | None]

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


#: glibc mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def _tune_allocator() -> None:
    """Linux/glibc, in a worker process of our own: serve the scratch arrays of the
    builders and checkers (up to tens of MB, allocated and freed many times per scenario)
    from the heap and keep up to 256 MB of freed heap instead of mapping and unmapping each
    one (by default glibc maps blocks above its dynamic threshold afresh, and every first
    touch of a fresh page is a page fault: 15-20 % of a sweep's CPU time was spent in the
    kernel).  The worker's memory goes back to the system when the sweep ends."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        mallopt = ctypes.CDLL("libc.so.6").mallopt
        mallopt(_M_MMAP_THRESHOLD, 32 << 20)      # glibc's largest allowed value
        mallopt(_M_TRIM_THRESHOLD, 256 << 20)
    except (OSError, AttributeError):
        pass


def _init_worker(tables_spec, human_spec) -> None:
    """ProcessPoolExecutor initializer: load the tables once per worker process."""
    _die_with_parent()
    _tune_allocator()
    _WORKER["tables"] = _load_tables(tables_spec)
    _WORKER["human"] = (_WORKER["tables"] if human_spec is _SAME
                        else _load_tables(human_spec))


_SAME = "__same__"


def _run_in_worker(unit):
    return _run_unit(unit, _WORKER["tables"], _WORKER["human"])


def _run_with_tables(unit, tables, human_tables):
    """Dask task: the tables arrive as scattered data."""
    return _run_unit(unit, tables, human_tables)


def units(tasks: Sequence[Task]) -> list[list[Task]]:
    """The tasks grouped into units of work: scenarios that differ only in ``v0`` (same
    driver, lead car, road and horizon; valid; no robust bounds; every property with
    per-state values, :func:`mcadas.adas.batch.per_state`) form one unit, which builds and
    checks one model for all of them (:mod:`mcadas.adas.batch`); every other task is a
    unit of its own.  Units keep the order of their first task."""
    from ..pctl import parse_property
    from .batch import per_state
    from .scenario import Scenario

    ok_props: dict[str, bool] = {}

    def groupable(props) -> bool:
        for texts in props.values():
            for t in texts:
                if t not in ok_props:
                    try:
                        ok_props[t] = per_state(parse_property(t))
                    except Exception:  # noqa: BLE001 - checked alone, with its error
                        ok_props[t] = False
                if not ok_props[t]:
                    return False
        return True

    out: list[list[Task]] = []
    by_key: dict[tuple, list[Task]] = {}
    for task in tasks:
        _index, scen, props, gamma, length, robust = task
        key = None
        if robust is None and groupable(props):
            try:
                s = Scenario(*scen, length=length)
                key = (s.driver, s.v1, s.x1, s.length, s.horizon, gamma,
                       tuple((k, tuple(v)) for k, v in props.items()))
            except Exception:  # noqa: BLE001 - its rows carry the error
                key = None
        if key is not None and key in by_key and all(
                _v0(t) != s.v0 for t in by_key[key]):
            by_key[key].append(task)
            continue
        unit = [task]
        out.append(unit)
        if key is not None and key not in by_key:
            by_key[key] = unit
    return out


def _v0(task: Task) -> int:
    from .scenario import Scenario

    return Scenario(*task[1], length=task[4]).v0


def _run_unit(unit: Sequence[Task], tables, human_tables) -> list[tuple[int, list[SweepRow]]]:
    """``(index, rows)`` of every task of a unit (see :func:`units`)."""
    if len(unit) == 1:
        return [_run_scenario(unit[0], tables, human_tables)]
    try:
        got = _run_group(unit, tables, human_tables)
    except Exception:  # noqa: BLE001 - each scenario alone gives its rows and errors
        got = None
    if got is None:
        return [_run_scenario(t, tables, human_tables) for t in unit]
    return got


def _run_group(unit: Sequence[Task], tables, human_tables):
    """One model per system for the scenarios of a unit (they differ only in ``v0``), all
    properties checked on it once, each scenario's rows read at its initial state; its
    sizes are those of its own reachable part.  ``build_seconds`` and ``seconds`` are the
    shared model's, divided among the scenarios.  ``None`` if a property fails on the
    shared model (the scenarios then run alone, for their own errors)."""
    from ..api import check_many
    from .assist import Interventions
    from .batch import build_union, reachable_sizes
    from .scenario import Scenario

    scens = [Scenario(*t[1], length=t[4]) for t in unit]
    props, gamma = unit[0][2], unit[0][3]
    k = len(unit)
    rows: list[list[SweepRow]] = [[] for _ in unit]
    for system, texts in props.items():
        t0 = time.perf_counter()
        if system == "human":
            model = build_union("human", scens, human_tables)
        else:
            model = build_union("adas", scens, tables, Interventions(gamma=gamma))
        sizes = reachable_sizes(model, k)
        build_s = (time.perf_counter() - t0) / k
        consts = {"length": scens[0].length, "max_time": scens[0].horizon_for(system)}
        got = check_many(model, texts, errors="return", constants=consts)
        results = [r for r in got if isinstance(r, CheckResult)]
        if len(results) != len(got):
            return None
        for i, task in enumerate(unit):
            for text, r in zip(texts, results):
                row = _base_row(task[1], system, text)
                row["build_seconds"] = build_s
                row["states"], row["choices"], row["transitions"] = sizes[i]
                vals = np.asarray(r.values)
                if vals.dtype == np.bool_:
                    row["value"] = bool(vals[i])
                else:
                    row["value"] = float(vals[i])
                    row["lower"] = None if r.lower is None else float(r.lower[i])
                    row["upper"] = None if r.upper is None else float(r.upper[i])
                row["accuracy"] = r.accuracy
                row["seconds"] = r.time_s / k
                rows[i].append(row)
    return [(t[0], rs) for t, rs in zip(unit, rows)]


def _err_text(e: BaseException) -> str:
    msg = " ".join(str(e).split())
    return f"{type(e).__name__}: {msg}" if msg else type(e).__name__


def _base_row(scen, system: str, prop: str) -> SweepRow:
    return {"driver": _driver_value(scen[0]), "v0": _scalar(scen[1]), "v1": _scalar(scen[2]),
            "x1": _scalar(scen[3]), "system": system, "property": prop, "value": None,
            "lower": None, "upper": None, "states": None, "transitions": None,
            "choices": None, "seconds": None, "error": "", "accuracy": "",
            "build_seconds": None}


def _run_scenario(task: Task, tables, human_tables) -> tuple[int, list[SweepRow]]:
    """Build each system's model once and check all its properties: ``(index, rows)``."""
    from ..api import check_many
    from .assist import Interventions, build_adas_mdp
    from .driver import build_human_dtmc
    from .scenario import Scenario

    index, scen, props, gamma, length, robust = task
    rows: list[SweepRow] = []
    scenario = None
    err = ""
    try:
        scenario = Scenario(*scen, length=length)
    except Exception as e:  # noqa: BLE001 - recorded in the output
        err = _err_text(e)
    for system, texts in props.items():
        model: Dtmc | Mdp | None = None
        build_err = ""
        build_s: float | None = None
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
        results: Sequence[CheckResult | Exception | None] = [None] * len(texts)
        bounds: list = [None] * len(texts)
        if model is not None and scenario is not None:
            # one call for all properties: reachability deadlines share one backward pass
            consts = {"length": scenario.length, "max_time": scenario.horizon_for(system)}
            results = check_many(model, texts, errors="return", constants=consts,
                                 scheduler=robust is not None and system == "adas")
            if robust is not None:
                bounds = _bounds(robust, scenario, system, texts, consts, model, results,
                                 tables if system == "adas" else human_tables, gamma)
        for text, r, bd in zip(texts, results, bounds):
            row = _base_row(scen, system, text)
            if robust is not None:
                row["confidence"] = robust["confidence"]
                row["correction"] = robust["correction"]
                row["robust_lower"] = row["robust_upper"] = None
                row["robust_value"] = row["nominal_worst"] = None
                if isinstance(bd, Exception):
                    row["error"] = f"robust bounds: {_err_text(bd)}"
                elif bd is not None:
                    row.update(bd)
            row["build_seconds"] = build_s
            if model is None or r is None:
                row["error"] = build_err
                rows.append(row)
                continue
            row["states"] = int(model.n_states)
            row["transitions"] = int(model.n_transitions)
            row["choices"] = int(model.n_choices)
            try:
                if isinstance(r, Exception):
                    raise r
                v = r.value
                if isinstance(v, (bool, np.bool_)):
                    row["value"] = bool(v)
                else:
                    row["value"] = float(r)
                    lo, hi = r.value_lower, r.value_upper
                    row["lower"] = None if lo is None else float(lo)
                    row["upper"] = None if hi is None else float(hi)
                row["accuracy"] = r.accuracy
            except Exception as e:  # noqa: BLE001
                row["error"] = _err_text(e)
            row["seconds"] = None if isinstance(r, Exception) else r.time_s
            rows.append(row)
    return index, rows


def _bounds(robust, scenario, system, texts, consts, model, results, tables, gamma) -> list:
    """Robust bound columns per property (None: no bounds; an exception: they failed)."""
    from ..pctl import ast as A
    from ..pctl import parse_property
    from .assist import Interventions
    from .robust import property_bounds

    wanted = robust["properties"].get(system)
    sel = [i for i, t in enumerate(texts) if wanted is None or t in wanted]
    out: list = [None] * len(texts)
    if not sel:
        return out
    nodes = [A.substitute(parse_property(texts[i]), consts) for i in sel]
    got: list
    try:
        got = property_bounds(scenario, system, nodes, model, [results[i] for i in sel],
                              tables, confidence=robust["confidence"],
                              correction=robust["correction"],
                              interventions=Interventions(gamma=gamma))
    except Exception as e:  # noqa: BLE001 - recorded in the output
        got = [e] * len(sel)
    for i, g in zip(sel, got):
        out[i] = g
    return out


def _specs(tables, human_tables):
    """Resolve ``None`` (simulated tables) once here so the cache is filled before workers."""
    t = _load_tables(tables) if tables is None else tables
    h = _SAME if human_tables is None else human_tables
    return t, h


def _failed_unit(unit: Sequence[Task], e: BaseException) -> list[tuple[int, list[SweepRow]]]:
    return [(t[0], _failed(t, e)) for t in unit]


def _failed(task: Task, e: BaseException) -> list[SweepRow]:
    """The rows of a scenario that could not run at all, each with the error."""
    _index, scen, props = task[:3]
    rows = []
    for s, ps in props.items():
        for p in ps:
            row = _base_row(scen, s, p)
            row["error"] = _err_text(e)
            rows.append(row)
    return rows


def _run_local(work, n, tables, human_tables, emit) -> None:
    """Run the units ``work`` (:func:`units`) in this process (``n <= 1``) or in ``n``
    worker processes; ``emit(index, rows)`` per scenario."""
    t, h = _specs(tables, human_tables)
    if n <= 1:
        tt = _load_tables(t)
        hh = tt if h is _SAME else _load_tables(h)
        for unit in work:
            for got in _run_unit(unit, tt, hh):
                emit(*got)
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(max_workers=n, initializer=_init_worker, initargs=(t, h))
    try:
        futs = {pool.submit(_run_in_worker, unit): unit for unit in work}
        for fut in as_completed(futs):
            try:
                result = fut.result()
            except BrokenProcessPool as e:
                raise SweepError(f"a worker process died ({e}); the finished scenarios are "
                                 f"saved, run again with resume to continue") from None
            except Exception as e:  # noqa: BLE001 - could not run this unit: record it
                result = _failed_unit(futs[fut], e)
            for got in result:
                emit(*got)
    except BaseException:
        # interrupted: do not wait for queued work; running workers are stopped
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in list(getattr(pool, "_processes", {}).values()):
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _run_dask(work, client, tables, human_tables, emit) -> None:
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
        for unit in work:
            f = client.submit(_run_with_tables, unit, tf, hf, pure=False)
            bykey[f.key] = (f, unit)
        try:
            for fut in as_completed([f for f, _ in bykey.values()]):
                unit = bykey.pop(fut.key)[1]
                try:
                    result = fut.result()
                except KilledWorker as e:
                    raise SweepError(f"Dask workers died running a scenario ({e}); the "
                                     f"finished scenarios are saved, run again with resume "
                                     f"to continue") from None
                except Exception as e:  # noqa: BLE001 - could not run this unit: record it
                    result = _failed_unit(unit, e)
                for got in result:
                    emit(*got)
                fut.release()
        except BaseException:
            client.cancel([f for f, _ in bykey.values()])
            raise
    finally:
        if own:
            client.close()
