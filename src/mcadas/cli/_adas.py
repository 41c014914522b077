"""``mcadas adas ...``: the driver-assistance toolkit on the command line.

The subcommands live in these modules: ``_adas_models`` (build, verify, synthesize, simulate
and the paper's case study when no subcommand is given), ``_adas_sweep`` (sweep, plot,
evaluate), ``_adas_tables`` (tables) and ``_adas_pareto`` (pareto).
"""

from __future__ import annotations

#: the options of ``mcadas adas`` itself (Case Study 1); anything else belongs to a subcommand
_CASE_STUDY_OPTIONS = ("-o", "--output", "--tables", "--human-tables", "--runs", "--seed",
                       "--progress", "-h", "--help")


def register(sub) -> None:
    from . import _adas_models, _adas_pareto, _adas_sweep, _adas_tables, _Parser

    p = sub.add_parser("adas", help="driver assistance",
                       description="Correct-by-construction ADAS on an ACT-R driver model. "
                       "Without a subcommand: the paper's Case Study 1 (the headline "
                       "scenario; options -o, --tables, --human-tables, --runs, --seed, "
                       "--progress).")
    p.__class__ = type("_AdasParser", (_AdasParserMixin, _Parser), {})
    adas_sub = p.add_subparsers(dest="adas_command", metavar="SUBCOMMAND",
                                parser_class=_Parser)
    _adas_models.register(p, adas_sub)
    _adas_sweep.register(p, adas_sub)
    _adas_tables.register(p, adas_sub)
    _adas_pareto.register(p, adas_sub)
    names = list(adas_sub.choices)
    p._adas_subcommands = names
    # `mcadas --help` lists every subcommand, whatever was registered above
    for action in sub._choices_actions:
        if action.dest == "adas":
            action.help = ("driver assistance: " + ", ".join(names)
                           + " (no subcommand: the paper's Case Study 1)")


class _AdasParserMixin:
    """``mcadas adas --v0 12``: say that ``mcadas adas`` runs Case Study 1 and that scenario
    options belong to its subcommands, instead of argparse's "invalid choice: '12'"."""

    _adas_args: list = []
    _adas_subcommands: list = []

    def parse_known_args(self, args=None, namespace=None):
        self._adas_args = list(args or [])
        return super().parse_known_args(args, namespace)

    def error(self, message):
        subs = self._adas_subcommands
        first_sub = next((a for a in self._adas_args if a in subs), None)
        foreign = [a.split("=", 1)[0] for a in self._adas_args
                   if a.startswith("-") and a.split("=", 1)[0] not in _CASE_STUDY_OPTIONS]
        if first_sub is None and foreign:
            opt = foreign[0]
            message = (f"{opt} is not an option of 'mcadas adas' itself, which runs the "
                       f"paper's Case Study 1 (options: -o, --tables, --human-tables, --runs, "
                       f"--seed, --progress); scenario options such as {opt} belong to its "
                       f"subcommands, "
                       f"e.g. 'mcadas adas verify {opt} ...' (subcommands: {', '.join(subs)}; "
                       f"see 'mcadas adas SUBCOMMAND --help')")
        super().error(message)
