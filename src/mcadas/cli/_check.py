"""``mcadas check MODEL PROPERTY ...``: model checking from the command line."""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from pathlib import Path

from .._atomic import atomic_write
from ..engine.env import METHODS
from ..errors import NumericalError, UserError
from ._adas_models import add_progress_option
from ._models import _add_overrides, _load

PROPERTY_FILE_EXTENSIONS = (".props", ".pctl", ".prctl", ".csl")


def register(sub) -> None:
    p = sub.add_parser(
        "check", help="check PCTL properties on a model file",
        description="Check PRISM/Storm-syntax properties (P, R, S, T operators, filters) on a "
                    "model file (.npz, .tra, .drn). Results carry their accuracy: exact, "
                    "bounded [lower, upper], or estimated.")
    p.add_argument("model", metavar="MODEL")
    p.add_argument("properties", metavar="PROPERTY", nargs="*",
                   help="properties, e.g. 'Pmin=? [F crash]', or property files (.props, "
                        ".pctl, .prctl)")
    p.add_argument("--props", metavar="FILE", action="append", default=[],
                   help="property file (PRISM/Storm syntax); repeatable")
    p.add_argument("--const", metavar="NAME=VALUE[,NAME=VALUE]", action="append",
                   default=[], help="values of constants, e.g. --const T=21,length=500")
    p.add_argument("--method", default="auto",
                   choices=list(METHODS),
                   help="solution method (default auto: sound)")
    p.add_argument("--precision", type=float, default=None,
                   help="required gap between lower and upper bound (default 1e-6; "
                        "multi(...) queries: 1e-4 absolute)")
    p.add_argument("--absolute", action="store_true",
                   help="precision is absolute (default: relative, as PRISM and Storm)")
    p.add_argument("--max-iterations", type=int, default=None)
    p.add_argument("--scheduler", metavar="OUT.json",
                   help="write the optimal scheduler(s) of MDP properties to a JSON file")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per property on its own line")
    p.add_argument("--lex-tolerance", type=float, default=0.0, metavar="EPS",
                   help="multilex(...): accept schedulers within EPS of the first "
                        "objective's optimum (default 0: exactly optimal)")
    add_progress_option(p)
    _add_overrides(p)
    p.set_defaults(func=cmd_check)


def _collect(args):
    """[(label, text_or_node, constants, where)] in order (``where``: ``file:line:column``
    of a property from a file, else None), or raise for unreadable files."""
    from ..pctl import parse_constants, parse_properties

    consts = parse_constants(*args.const) if args.const else {}
    files = list(args.props)
    items = []
    for t in args.properties:
        if Path(t).suffix.lower() in PROPERTY_FILE_EXTENSIONS and \
                re.fullmatch(r"[\w./\\:+-]+", t):
            files.append(t)
        else:
            items.append((t, t, None, None))
    for f in files:
        path = Path(f)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as e:
            raise UserError(f"{f}: cannot read property file ({e.strerror})") from None
        pf = parse_properties(text, source=str(path))
        values = pf.constant_values(consts)
        pf = pf.substitute(consts)
        for prop in pf:
            items.append((str(prop), prop.node, values,
                          f"{path}:{prop.line}" + (f":{prop.column}" if prop.column else "")))
    if not items:
        raise UserError("no property given: pass PROPERTY arguments or --props FILE")
    return items, consts


def cmd_check(args) -> int:
    from .. import api
    from ..engine.env import SolverEnv
    from ..pctl import parse_property

    items, consts = _collect(args)
    env = SolverEnv(method=args.method,
                    **({"precision": args.precision} if args.precision is not None else {}),
                    relative=not args.absolute,
                    **({"max_iterations": args.max_iterations} if args.max_iterations else {}))
    model = _load(args.model, args)
    status = 0
    schedulers = []
    for i, (label, prop, values, at) in enumerate(items, start=1):
        try:
            # a syntax error names the property by number and position and quotes it once
            where = "property" if len(items) == 1 else f"property {i}"
            node = parse_property(prop, source=where) if isinstance(prop, str) else prop
            r = api.check(model, node, constants=values if values is not None else consts,
                          env=env, scheduler=bool(args.scheduler) and model.is_mdp,
                          lex_tolerance=args.lex_tolerance, progress=args.progress)
            if isinstance(prop, str):  # report the property as the user wrote it
                r = dataclasses.replace(r, property=label)
        except (UserError, NumericalError) as e:
            status = 2 if isinstance(e, UserError) else 1
            msg = _property_error(label, e)
            if at is not None:      # a property of a file: name its file:line:column
                msg = f"{at}: {msg}"
            if args.json:
                print(json.dumps({"property": label, "error": msg if at else str(e)}))
            else:
                print(f"mcadas: error: {msg}", file=sys.stderr)
            continue
        if args.json:
            print(json.dumps(r.to_json()), flush=True)
        else:
            print(f"{r.property}: {r.summary()}", flush=True)
            for n in r.notes:
                print(f"  note: {n}")
        if args.scheduler and r.multi is not None:
            schedulers.extend(_multi_schedulers(r, model))
        elif args.scheduler and r.scheduler is not None:
            entry = {"property": r.property, **r.scheduler.to_json()}
            if model.action_labels is not None and entry.get("kind") == "memoryless":
                rows = model.group_starts[:-1] + r.scheduler.choices
                entry["actions"] = [None if a is None else str(a)
                                    for a in model.action_labels[rows]]
            schedulers.append(entry)
    if args.scheduler:
        if not model.is_mdp:
            print("note: the model is a DTMC; no scheduler to write", file=sys.stderr)
        else:
            atomic_write(Path(args.scheduler), json.dumps(schedulers))
    return status


def _multi_schedulers(r, model) -> list:
    """One JSON entry per Pareto vertex, or the mixture of a numerical/achievability
    query (with its randomised memoryless form when there is one)."""
    from ..engine.multiobjective import mixture_to_randomized

    res = r.multi
    work = res.work
    extra = {}
    if work.memory_of is not None:
        extra = {"product": {"memory": work.memory, "state": work.state_of.tolist(),
                             "memory_of": work.memory_of.tolist()}}
    out = []
    if res.kind == "pareto":
        for i, (pt, s) in enumerate(zip(res.pareto, res.schedulers)):
            e = {"property": r.property, "vertex": i, "point": [float(x) for x in pt],
                 **s.to_json(), **extra}
            labels = work.mdp.action_labels
            if labels is not None and hasattr(s, "choices"):
                rows = work.mdp.group_starts[:-1] + s.choices
                e["actions"] = [None if a is None else str(a) for a in labels[rows]]
            elif not hasattr(s, "choices"):       # a constrained front: mixtures
                rz = mixture_to_randomized(work, s)
                if rz is not None:
                    e["memoryless"] = rz.to_json()
            out.append(e)
    elif res.scheduler is not None:
        e = {"property": r.property, "value": r.value, **res.scheduler.to_json(), **extra}
        rz = mixture_to_randomized(work, res.scheduler)
        if rz is not None:
            e["memoryless"] = rz.to_json()
        out.append(e)
    return out


def _property_error(label: str, e: Exception) -> str:
    """One line: the property once, where it went wrong, what was expected."""
    msg = " ".join(str(e).split())
    if getattr(e, "column", None) is not None or label in msg:
        return msg                       # the parser's message already quotes the property
    return f"property '{label}': {msg}"
