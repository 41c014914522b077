"""``mcadas info`` and ``mcadas convert``: describe a model file, convert between formats."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import UserError


def register(sub) -> None:
    """Add the ``info`` and ``convert`` subcommands to an argparse subparsers object."""
    p = sub.add_parser("info", help="describe a model file (.prism/.pm/.nm, .npz, .tra, .drn)",
                       description="Print the size, labels, variables and reward structures "
                                   "of a model file (a PRISM-language model is built first).")
    p.add_argument("model", metavar="MODEL", help="model file: .prism/.pm/.nm (PRISM "
                                                  "language), .npz, .tra (PRISM explicit) or "
                                                  ".drn (Storm)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    _add_const(p)
    _add_overrides(p)
    p.set_defaults(func=cmd_info)

    b = sub.add_parser("build", help="build a PRISM-language model into an explicit file",
                       description="Build a PRISM-language model (.prism, .pm, .nm: dtmc or "
                                   "mdp) natively and write it as .npz, .tra (PRISM explicit, "
                                   "with .lab .sta .srew .trew) or .drn (Storm). Writing is "
                                   "atomic.")
    b.add_argument("model", metavar="MODEL.prism")
    b.add_argument("-o", "--output", metavar="OUT", required=True,
                   help="output file: .npz, .tra or .drn")
    _add_const(b)
    b.add_argument("--keep-deadlocks", action="store_true",
                   help="reject states without an enabled command instead of adding "
                        "self-loops")
    b.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    b.set_defaults(func=cmd_build)

    c = sub.add_parser("convert", help="convert a model between npz, PRISM explicit and DRN",
                       description="Convert IN to OUT; formats are inferred from the "
                                   "extensions (.npz, .tra, .drn). Writing is atomic.")
    c.add_argument("input", metavar="IN")
    c.add_argument("output", metavar="OUT")
    _add_const(c)
    _add_overrides(c)
    c.add_argument("--force", action="store_true",
                   help="overwrite OUT if it exists")
    c.set_defaults(func=cmd_convert)


def _add_const(p) -> None:
    p.add_argument("--const", metavar="NAME=VALUE[,NAME=VALUE]", action="append",
                   default=[], help="values of constants (PRISM-language models and "
                                    "properties), e.g. --const N=4,K=2")


def _add_overrides(p) -> None:
    g = p.add_argument_group("PRISM explicit sibling files (default: found by stem)")
    g.add_argument("--lab", metavar="FILE", help="labels file (.lab)")
    g.add_argument("--sta", metavar="FILE", help="state valuations file (.sta)")
    g.add_argument("--srew", metavar="FILE", action="append",
                   help="state rewards file (.srew); repeatable; NAME=FILE sets the name")
    g.add_argument("--trew", metavar="FILE", action="append",
                   help="transition rewards file (.trew); repeatable; NAME=FILE sets the name")
    g.add_argument("--keep-deadlocks", action="store_true",
                   help="reject states without transitions instead of adding self-loops")


def _reward_arg(values):
    if not values:
        return None
    named = {}
    plain = []
    for v in values:
        name, sep, path = v.partition("=")
        if sep and name and not Path(v).exists():
            named[name] = path
        else:
            plain.append(v)
    if named and plain:
        raise UserError("give either all reward files as NAME=FILE or none")
    return named or plain


def _load(path, args):
    from ..models.io import load_model
    from ..prism import is_prism_path

    if is_prism_path(path):
        return _load_prism(path, args)
    return load_model(path, labels=args.lab, states=args.sta,
                      state_rewards=_reward_arg(args.srew),
                      transition_rewards=_reward_arg(args.trew),
                      fix_deadlocks=not args.keep_deadlocks)


def _load_prism(path, args):
    import warnings

    from ..pctl import parse_constants
    from ..prism import PrismWarning, load_prism

    given = [x for x in ("lab", "sta", "srew", "trew") if getattr(args, x, None)]
    if given:
        raise UserError(f"--{given[0]} is for PRISM explicit (.tra) models, not {path}")
    consts = parse_constants(*getattr(args, "const", None) or [])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", PrismWarning)
        model = load_prism(path, consts, fix_deadlocks=not args.keep_deadlocks)
    import sys
    for w in caught:
        if issubclass(w.category, PrismWarning):
            print(f"warning: {w.message}", file=sys.stderr)
    return model


def cmd_build(args) -> int:
    from ..models.io import format_of, prism_paths, save_model
    from ..prism import is_prism_path

    if not is_prism_path(args.model):
        raise UserError(f"{args.model}: mcadas build reads PRISM-language models (.prism, "
                        f".pm, .nm); use mcadas convert for explicit files")
    fmt = format_of(args.output)
    import time
    t0 = time.perf_counter()
    model = _load_prism(args.model, args)
    dt = time.perf_counter() - t0
    targets = prism_paths(model, args.output) if fmt == "prism" else [Path(args.output)]
    existing = [str(t) for t in targets if t.exists()]
    if existing and not args.force:
        raise UserError(f"{existing[0]} exists; use --force to overwrite")
    written = save_model(model, args.output)
    extra = f", {model.n_choices:,} choices" if model.is_mdp else ""
    print(f"built {args.model} in {dt:.2f} s: {model.kind}, {model.n_states:,} states{extra}, "
          f"{model.n_transitions:,} transitions; wrote {', '.join(str(w) for w in written)}")
    return 0


def describe(model) -> dict:
    """A JSON-ready summary of a model (what ``mcadas info --json`` prints)."""
    labels = {k: int(np.count_nonzero(v)) for k, v in sorted(model.labels.items())}
    variables: dict[str, dict[str, object]] = {}
    if model.valuations is not None:
        for nm in model.valuations.names:
            col = model.valuations[nm]
            if model.valuations.is_bool(nm):
                variables[nm] = {"type": "bool", "values": sorted({bool(x) for x in
                                                                    np.unique(col)})}
            else:
                variables[nm] = {"type": "int", "min": int(col.min()) if col.size else None,
                                 "max": int(col.max()) if col.size else None}
    rewards: dict[str, dict[str, object]] = {}
    for nm, rm in model.rewards.items():
        rewards[nm] = {"state": rm.state is not None, "action": rm.action is not None}
        if rm.state is not None:
            rewards[nm]["nonzero_states"] = int(np.count_nonzero(rm.state))
        if rm.action is not None:
            rewards[nm]["nonzero_choices"] = int(np.count_nonzero(rm.action))
    init = model.initial_states
    return {
        "type": model.kind,
        "states": model.n_states,
        "transitions": model.n_transitions,
        "choices": model.n_choices,
        "initial_states": [int(s) for s in init[:20]],
        "n_initial_states": int(len(init)),
        "labels": labels,
        "variables": variables,
        "rewards": rewards,
        "action_labels": (None if model.action_labels is None else
                          sorted({str(a) for a in model.action_labels if a is not None})[:50]),
        "fixed_deadlocks": int(model.n_fixed_deadlocks),
    }


def cmd_info(args) -> int:
    d = describe(_load(args.model, args))
    d = {"file": str(args.model), **d}
    if args.json:
        print(json.dumps(d))
        return 0
    init = ", ".join(map(str, d["initial_states"]))
    if d["n_initial_states"] > len(d["initial_states"]):
        init += f", ... ({d['n_initial_states']} in all)"
    out = [f"{d['file']}: {d['type'].upper()}",
           f"  states:          {d['states']:,}",
           f"  choices:         {d['choices']:,}" if d["type"] == "mdp" else None,
           f"  transitions:     {d['transitions']:,}",
           f"  initial states:  {init}",
           f"  fixed deadlocks: {d['fixed_deadlocks']}",
           "  labels:          " + (", ".join(f"{k} ({v:,})" for k, v in d["labels"].items())
                                     or "none")]
    if d["variables"]:
        out.append("  variables:")
        for nm, v in d["variables"].items():
            rng = ("bool" if v["type"] == "bool" else f"int {v['min']}..{v['max']}")
            out.append(f"    {nm:<14} {rng}")
    else:
        out.append("  variables:       none")
    if d["rewards"]:
        out.append("  rewards:")
        for nm, r in d["rewards"].items():
            parts = []
            if r["state"]:
                parts.append(f"state ({r['nonzero_states']:,} non-zero)")
            if r["action"]:
                parts.append(f"action ({r['nonzero_choices']:,} non-zero)")
            out.append(f"    {nm:<14} {', '.join(parts) or 'empty'}")
    else:
        out.append("  rewards:         none")
    if d["action_labels"]:
        out.append("  actions:         " + ", ".join(d["action_labels"]))
    print("\n".join(x for x in out if x is not None))
    return 0


def cmd_convert(args) -> int:
    from ..models.io import format_of, prism_paths, save_model

    format_of(args.output)  # fail on a bad extension before reading anything
    if Path(args.input).resolve() == Path(args.output).resolve():
        raise UserError("IN and OUT are the same file")
    model = _load(args.input, args)
    if format_of(args.output) == "prism":
        targets = prism_paths(model, args.output)
    else:
        targets = [Path(args.output)]
    existing = [str(t) for t in targets if t.exists()]
    if existing and not args.force:
        raise UserError(f"{existing[0]} exists; use --force to overwrite")
    written = save_model(model, args.output)
    print(f"wrote {', '.join(str(w) for w in written)} ({model.kind}, {model.n_states:,} "
          f"states, {model.n_transitions:,} transitions)")
    return 0
