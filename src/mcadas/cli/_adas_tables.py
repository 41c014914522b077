"""``mcadas adas tables``: simulate mcadas's own lookup tables and write them as CSV."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import UserError
from ._adas_models import add_progress_option


def register(adas_parser, sub) -> None:
    t = sub.add_parser(
        "tables", help="simulate the lookup tables and write them in the published CSV format",
        description="Simulate the lane-change table with mcadas's Monte-Carlo ACT-R model "
                    "(cached), compute the acceleration and decision-making tables, and write "
                    "control_table.csv, acc_table.csv and dm_table.csv to DIR, ready for "
                    "--tables DIR.")
    t.add_argument("-o", "--output", metavar="DIR", required=True, help="output directory")
    t.add_argument("--runs", type=int, default=100,
                   help="Monte-Carlo runs per table row (default 100, as published)")
    t.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    t.add_argument("--gain-sets", choices=["adas", "human"], default="adas",
                   help="adas: the three steering gain sets C1, C2, C3 (103,200 rows; the C1 "
                        "rows serve the human chain); human: C1 only (34,400 rows)")
    t.add_argument("--no-cache", action="store_true", help="simulate even if cached")
    add_progress_option(t)
    t.set_defaults(func=cmd_tables)


def cmd_tables(args) -> int:
    from ..adas.tablegen import save_tables, simulated_tables
    from ..adas.tables import ADAS_GAINS, HUMAN_GAINS

    if args.runs < 1:
        raise UserError("--runs must be a positive integer")
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a directory")
    tables = simulated_tables(runs=args.runs, seed=args.seed,
                              gains=ADAS_GAINS if args.gain_sets == "adas" else HUMAN_GAINS,
                              use_cache=not args.no_cache, progress=args.progress)
    out.mkdir(parents=True, exist_ok=True)
    save_tables(tables, out)
    c = tables.control
    means = ", ".join(f"C{k + 1} {c.crash[:, k].mean():.3f}" for k in range(c.n_gains))
    print(f"wrote {out}/control_table.csv ({c.crash.size} rows), acc_table.csv, dm_table.csv; "
          f"{tables.source}; mean collision probability {means}", file=sys.stdout)
    return 0
