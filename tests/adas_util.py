"""Hand-made constant lookup tables for tests that need no reference data."""

import numpy as np

from mcadas.adas.tables import AccTable, ControlTable, DmTable, Tables


def constant_tables(*, gains, crash, dx, vf, dt, acc, p1, p2) -> Tables:
    """Tables whose every entry is the given constant (``gains`` steering gain sets)."""
    shape = (2, gains, 43, 20, 20)
    return Tables(ControlTable(np.full(shape, float(crash)), np.full(shape, dx, np.int64),
                               np.full(shape, vf, np.int64), np.full(shape, dt, np.int64),
                               gains=((15.0, 3.0, 5.0),) * gains),
                  AccTable(np.full((80, 20), acc, np.int64)),
                  DmTable(np.full((3, 80, 20), float(p1)), np.full((3, 80), float(p2))))
