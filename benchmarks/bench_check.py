"""Check-time benchmark: mcadas against Storm (sound mode) on the same explicit model, and
against a bare scipy sparse matrix-vector product on the same matrix (the physical limit of
any iterative method: one Bellman step costs at least one SpMV).

Models (each skipped when its source is missing):

* the ADAS reference export ``adas_v5_2_25_15_50/out.tra`` (53,868 states):
  ``Pmin=? [F crashed]`` and ``Pmax=? [F x=500 & t<21]``;
* the largest generated ADAS MDP, ``Scenario("cautious", 21, 19, 68)`` (~448k states), when
  the builders and tables are present (same properties);
* a cyclic QVBS MDP: consensus N=4, K=2 (22,656 states): ``c2``, ``disagree``, ``steps_min``;
* QVBS DTMCs: crowds (TotalRuns=5, CrowdSize=10) and brp (N=512, MAX=5).

Every model is written as DRN and read by Storm, so both tools check the very same matrix.
Times are best of ``--repeat`` runs of the check only (no parsing or building).  Columns:
mcadas seconds, Storm seconds (``stormpy.environments.sound()``), one SpMV in seconds,
mcadas/Storm and mcadas/SpMV (how many matrix-vector products mcadas's time is worth).

Usage::

    python benchmarks/bench_check.py [--repeat 3] [--skip-large] [--shared DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

import mcadas
from mcadas.models.io import write_drn

from _common import SHARED, best_of  # noqa: E402


def spmv_time(model, repeat=20):
    P = model.transitions
    x = np.random.default_rng(0).random(P.shape[1])
    P @ x
    t, _ = best_of(lambda: P @ x, repeat)
    return t


def storm_time(path, props, repeat):
    try:
        import stormpy
    except ImportError:
        return None
    sm = stormpy.build_model_from_drn(str(path))
    env = stormpy.environments.sound()
    out = {}
    for name, prop in props:
        p = stormpy.parse_properties(prop)[0]
        t, r = best_of(lambda: stormpy.model_checking(sm, p, environment=env), repeat)
        init = sm.initial_states[0]
        out[name] = (t, r.at(init) if hasattr(r, "at") else r.get_value(init))
    return out


def qvbs_model(bench, model_file, constants, tmp):
    """Build a QVBS PRISM model with stormpy and export it to DRN (valuations included)."""
    import stormpy
    prog = stormpy.parse_prism_program(str(SHARED / "qvbs-src" / "ahartmanns+qcomp" /
                                           "benchmarks" / bench / model_file))
    if constants:
        spec = ",".join(f"{k}={v}" for k, v in constants.items())
        prog = stormpy.io.instantiate_constants(prog, spec)[0]
    opts = stormpy.BuilderOptions(build_full=True)
    opts.set_build_state_valuations()
    opts.set_build_all_labels()
    opts.set_build_all_reward_models()
    sm = stormpy.build_model(prog, options=opts)
    path = Path(tmp) / (Path(model_file).stem + ".drn")
    stormpy.io.export_to_drn(sm, str(path))
    return mcadas.load_model(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-large", action="store_true", help="skip the 448k-state ADAS MDP")
    ap.add_argument("--shared", type=Path, default=SHARED)
    args = ap.parse_args(argv)
    globals()["SHARED"] = args.shared

    adas_props = [("Pmin crashed", 'Pmin=? [F "crashed"]'),
                  ("Pmax x=500&t<21", "Pmax=? [F x=500 & t<21]")]
    models = []
    tra = args.shared / "reference/cbc_adas/explicit/adas_v5_2_25_15_50/out.tra"
    if tra.exists():
        models.append(("ADAS export (2,25,15,50)", lambda tmp: mcadas.load_model(tra),
                       adas_props))
    tables = args.shared / "reference/cbc_adas/tables/adas_v5"
    if not args.skip_large and tables.is_dir():
        def large(tmp):
            from mcadas.adas import Scenario, build_adas_mdp, load_tables
            return build_adas_mdp(Scenario("cautious", 21, 19, 68), load_tables(tables))
        models.append(("ADAS MDP (3,21,19,68)", large, adas_props))
    try:
        import stormpy  # noqa: F401
        have_storm = True
    except ImportError:
        have_storm = False
        print("stormpy not installed: Storm columns are skipped", file=sys.stderr)
    if have_storm:
        models.append(("consensus N=4 K=2 (MDP)",
                       lambda tmp: qvbs_model("mdp/consensus", "consensus.4.prism",
                                              {"K": 2}, tmp),
                       [("c2", 'Pmin=? [F "finished"&"all_coins_equal_1"]'),
                        ("disagree", 'Pmax=? [F "finished"&!"agree"]'),
                        ("steps_min", 'R{"steps"}min=? [F "finished"]')]))
        models.append(("crowds 5/10 (DTMC)",
                       lambda tmp: qvbs_model("dtmc/crowds", "crowds.prism",
                                              {"TotalRuns": 5, "CrowdSize": 10}, tmp),
                       [("positive", "P=? [F observe0>1]")]))
        models.append(("brp N=512 MAX=5 (DTMC)",
                       lambda tmp: qvbs_model("dtmc/brp", "brp.prism",
                                              {"N": 512, "MAX": 5}, tmp),
                       [("p1", "P=? [F s=5]")]))

    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for title, make, props in models:
            model = make(tmp)
            path = Path(tmp) / "bench.drn"
            write_drn(model, path)
            # Storm needs the x/t conditions as labels: precompute them with mcadas
            storm_props = []
            extra = {}
            for name, prop in props:
                if "x=500" in prop:
                    extra["goal"] = mcadas.check(model, "x=500 & t<21").values.astype(bool)
                    storm_props.append((name, prop.replace("x=500 & t<21", '"goal"')))
                elif "observe0>1" in prop or "s=5" in prop:
                    cond = "observe0>1" if "observe0>1" in prop else "s=5"
                    extra["obs"] = mcadas.check(model, cond).values.astype(bool)
                    storm_props.append((name, prop.replace(cond, '"obs"')))
                else:
                    storm_props.append((name, prop))
            if extra:
                model_s = model.with_(labels={**model.labels, **extra})
                write_drn(model_s, path)
            spmv = spmv_time(model)
            st = storm_time(path, storm_props, args.repeat) if have_storm else None
            for name, prop in props:
                t, r = best_of(lambda: mcadas.check(model, prop), args.repeat)
                ts, vs = (st[name] if st else (None, None))
                rows.append((title, model.n_states, name, t, ts, spmv, r.value, vs, r.method))
                print(f"{title:26s} {name:18s} mcadas {t:8.3f}s  storm "
                      f"{'-' if ts is None else f'{ts:8.3f}s'}  spmv {spmv * 1e3:7.3f}ms  "
                      f"value {r.value:.9g} / {vs}  [{r.method}]", file=sys.stderr)

    print()
    print(f"{'model':26s} {'states':>8s} {'property':18s} {'mcadas s':>9s} {'Storm s':>9s} "
          f"{'SpMV ms':>8s} {'mc/Storm':>8s} {'mc/SpMV':>8s}  method")
    for title, n, name, t, ts, spmv, v, vs, meth in rows:
        ratio = "-" if ts is None else f"{t / ts:8.2f}"
        print(f"{title:26s} {n:8d} {name:18s} {t:9.3f} {'-' if ts is None else f'{ts:9.3f}'} "
              f"{spmv * 1e3:8.3f} {ratio:>8s} {t / spmv:8.0f}  {meth}")


if __name__ == "__main__":
    main()
