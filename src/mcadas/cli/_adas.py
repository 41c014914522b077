"""``mcadas adas ...``: the driver-assistance toolkit on the command line.

The subcommands live in these modules: ``_adas_models`` (build, verify, synthesize, simulate
and the paper's case study when no subcommand is given), ``_adas_sweep`` (sweep, plot,
evaluate), ``_adas_tables`` (tables) and ``_adas_pareto`` (pareto).
"""

from __future__ import annotations


def register(sub) -> None:
    from . import _adas_models, _adas_pareto, _adas_sweep, _adas_tables

    p = sub.add_parser("adas", help="driver assistance: build, verify, synthesize, simulate, "
                                    "sweep", description="Correct-by-construction ADAS on an "
                       "ACT-R driver model. Without a subcommand: the paper's Case Study 1.")
    adas_sub = p.add_subparsers(dest="adas_command", metavar="SUBCOMMAND",
                                parser_class=type(p))
    _adas_models.register(p, adas_sub)
    _adas_sweep.register(p, adas_sub)
    _adas_tables.register(p, adas_sub)
    _adas_pareto.register(p, adas_sub)
