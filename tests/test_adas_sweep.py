"""Scenario sweeps, resume after SIGKILL, local processes and Dask, figures, evaluation."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import mcadas
from mcadas.adas import Interventions, Scenario, build_adas_mdp, build_human_dtmc
from mcadas.adas.sweep import (COLUMNS, SweepError, classify_property, default_properties,
                               grid_scenarios, parse_axis, parse_drivers, read_results,
                               read_scenarios, resolve_properties, run_sweep,
                               sample_scenarios, to_array)
from adas_util import constant_tables

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REF = SHARED / "reference" / "cbc_adas"
SRC = Path(__file__).resolve().parents[1] / "src"


def tiny_tables(*, gains=3, crash=0.2, dx=150, vf=30, dt=6, acc=0, p1=0.5, p2=0.5):
    """Hand-made constant tables: small models (about 10k MDP states), no reference data."""
    return constant_tables(gains=gains, crash=crash, dx=dx, vf=vf, dt=dt, acc=acc, p1=p1,
                           p2=p2)


TINY = tiny_tables()
#: cheap scenarios on the tiny tables (about 10k ADAS states each)
CHEAP = [(1, 30, 20, 40), (2, 30, 20, 40), (3, 31, 20, 40)]
N_PROPS = {s: len(p) for s, p in resolve_properties().items()}
ROWS_PER_SCENARIO = sum(N_PROPS.values())


def _umask() -> int:
    um = os.umask(0)
    os.umask(um)
    return um


def _key(r):
    return (r["driver"], r["v0"], r["v1"], r["x1"], r["system"], r["property"])


def _values(rows):
    return {_key(r): r["value"] for r in rows}


@pytest.fixture(scope="module")
def serial_rows():
    return run_sweep(CHEAP, tables=TINY, workers=1, progress=False)


# ----------------------------------------------------------------------------- inputs
def test_parse_axis_forms():
    assert parse_axis("20:30") == list(range(20, 31))
    assert parse_axis("20:30:5") == [20, 25, 30]
    assert parse_axis("15,17, 19") == [15, 17, 19]
    assert parse_axis("15,20:22,15") == [15, 20, 21, 22]
    assert parse_axis(50) == [50]
    for bad in ("a:b", "30:20", "1:2:0", "1:2:3:4", ""):
        with pytest.raises(SweepError):
            parse_axis(bad)


def test_parse_drivers_forms():
    assert parse_drivers("all") == [1, 2, 3]
    assert parse_drivers("aggressive,Cautious") == [1, 3]
    assert parse_drivers("2") == [2] and parse_drivers("1:2") == [1, 2]
    assert parse_drivers(3) == [3]
    with pytest.raises(SweepError, match="unknown driver"):
        parse_drivers("reckless")
    with pytest.raises(SweepError, match="1, 2 or 3"):
        parse_drivers("4")


def test_grid_scenarios_order_and_size():
    g = grid_scenarios("all", "20:30", "15:25", "50")
    assert len(g) == 3 * 11 * 11 and g[0] == (1, 20, 15, 50) and g[-1] == (3, 30, 25, 50)


def test_sample_scenarios_reproducible_uniform_ranges():
    a = sample_scenarios(100, seed=7)
    assert a == sample_scenarios(100, seed=7) and a != sample_scenarios(100, seed=8)
    assert len(a) == 300                                  # every draw for the 3 drivers
    triples = {s[1:] for s in a}
    assert len(triples) == 100                            # distinct draws
    v0, v1, x1 = (np.array([t[i] for t in triples]) for i in range(3))
    assert v0.min() >= 15 and v0.max() <= 34 and v1.min() >= 15 and v1.max() <= 34
    assert x1.min() >= 10 and x1.max() <= 80
    assert len(set(x1)) > 30                              # spread over the range
    b = sample_scenarios(4, seed=0, drivers="average", v0="20:21", v1="15", x1="30:40:10")
    assert all(s[0] == 2 and s[1] in (20, 21) and s[2] == 15 and s[3] in (30, 40) for s in b)
    with pytest.raises(SweepError, match="distinct"):
        sample_scenarios(5, v0="20", v1="15", x1="30")


def test_read_scenarios_both_column_styles(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text("driver,v0,v1,x1,comment\naverage,25,15,50,headline\n3,20,18,40,x\n")
    assert read_scenarios(p) == [(2, 25, 15, 50), (3, 20, 18, 40)]
    q = tmp_path / "r.csv"
    q.write_text("v0,v1,x1_0,driver_type,other\n17,15,37,1,0.4\n17,15,37,2,0.2\n")
    assert read_scenarios(q) == [(1, 17, 15, 37), (2, 17, 15, 37)]
    n = tmp_path / "n.csv"
    n.write_text("v0,v1,x1\n25,15,50\n")                 # no driver column: all three
    assert [s[0] for s in read_scenarios(n)] == [1, 2, 3]
    bad = tmp_path / "b.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(SweepError, match="missing v0"):
        read_scenarios(bad)


def test_read_reference_box_plot_scenarios(shared_dir):
    sc = read_scenarios(REF / "reference_values" / "box_plots_48_scenarios.csv")
    assert len(sc) == 144 and len({s[1:] for s in sc}) == 48
    assert sc[0] == (1, 17, 15, 37)


def test_properties_defaults_names_and_files(tmp_path):
    d = resolve_properties()
    assert d["human"][0] == "P=? [F crash]" and d["adas"][0] == "Pmin=? [F crash]"
    assert [classify_property(p) for p in d["adas"][1:]] == [("liveness", t)
                                                            for t in range(16, 27)]
    assert classify_property(d["human"][-1]) == ("end", None) and len(d["human"]) == 13
    assert default_properties("adas") == d["adas"]
    n = resolve_properties("safety,liveness:20,21", systems=["adas"])
    assert n == {"adas": ["Pmin=? [F crash]", "Pmax=? [F x = 500 & t < 20]",
                          "Pmax=? [F x = 500 & t < 21]"]}
    f = tmp_path / "p.pctl"
    f.write_text("Pmin=? [ F crashed ];\nPmax=? [ F (x=length & t < 21) ]\n")
    got = resolve_properties(str(f))
    assert got["human"] == got["adas"] == ["Pmin=? [F crashed]", "Pmax=? [F x = 500 & t < 21]"]
    with pytest.raises(SweepError, match="not a file, not PCTL and not a list of names"):
        resolve_properties("speed")
    assert resolve_properties("Pmin=? [F crash]; Pmax=? [F x=length]", systems=["adas"]) == {
        "adas": ["Pmin=? [F crash]", "Pmax=? [F x = 500]"]}
    with pytest.raises(SweepError):
        resolve_properties(["P=? [F"])


def test_reference_property_files_resolve(shared_dir):
    h = resolve_properties(str(REF / "properties" / "human_storm_properties.pctl"))["human"]
    assert classify_property(h[2]) == ("conditional-liveness", 16) and "t = 30" in h[1]
    a = resolve_properties(str(REF / "properties" / "adas_v5_evaluation_verification.pctl"),
                           systems=["adas"])["adas"]
    assert [classify_property(p) for p in a] == [classify_property(p)
                                                 for p in default_properties("adas")]
    assert a[0] == "Pmin=? [F crashed]"


# ----------------------------------------------------------------------------- sweeps
def test_rows_columns_and_values_match_direct_checks(serial_rows, tmp_path):
    assert len(serial_rows) == len(CHEAP) * ROWS_PER_SCENARIO
    assert all(set(r) == set(COLUMNS) and not r["error"] for r in serial_rows)
    sc = Scenario(*CHEAP[0])
    models = {"human": build_human_dtmc(sc, TINY),
              "adas": build_adas_mdp(sc, TINY, Interventions(gamma=0.1))}
    for r in serial_rows[:ROWS_PER_SCENARIO]:
        m = models[r["system"]]
        assert (r["states"], r["transitions"], r["choices"]) == (
            m.n_states, m.n_transitions, m.n_choices)
        assert r["value"] == mcadas.check(m, r["property"]).value
        assert r["lower"] <= r["value"] <= r["upper"] and r["accuracy"] == "exact"
    # one build per (scenario, system): all its rows carry the same build time
    for s in ("human", "adas"):
        assert len({r["build_seconds"] for r in serial_rows[:ROWS_PER_SCENARIO]
                    if r["system"] == s}) == 1
    arr = to_array(serial_rows)
    assert arr.shape == (len(serial_rows),) and arr["value"][0] == serial_rows[0]["value"]


def test_csv_output_roundtrip(serial_rows, tmp_path):
    out = tmp_path / "r.csv"
    rows = run_sweep(CHEAP[:1], tables=TINY, workers=1, output=out)
    assert out.stat().st_mode & 0o044 == 0o044 & ~_umask()     # readable like any new file
    with open(out, newline="") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == COLUMNS
    assert header[:14] == ["driver", "v0", "v1", "x1", "system", "property", "value", "lower",
                           "upper", "states", "transitions", "choices", "seconds", "error"]
    back = read_results(out)
    assert _values(back) == _values(rows) == {k: v for k, v in _values(serial_rows).items()
                                              if k[:4] == CHEAP[0]}
    with pytest.raises(SweepError, match="exists"):
        run_sweep(CHEAP[:1], tables=TINY, workers=1, output=out)


def test_failures_are_recorded_and_do_not_stop(tmp_path):
    scen = [(2, 14, 15, 40), ("reckless", 30, 20, 40), CHEAP[0]]
    rows = run_sweep(scen, tables=TINY, workers=1, output=tmp_path / "f.csv",
                     properties=["safety", "P=? [F x=500]"])
    by = {}
    for r in rows:
        by.setdefault((r["driver"], r["v0"]), []).append(r)
    assert all("v0 must be in 15..34" in r["error"] for r in by[(2, 14)])
    assert all("unknown driver" in r["error"] for r in by[("reckless", 30)])
    good = by[(1, 30)]
    human = [r for r in good if r["system"] == "human"]
    adas = [r for r in good if r["system"] == "adas"]
    assert all(not r["error"] for r in human)
    # P=? on the MDP is refused by the checker; the safety row of the same model is fine
    assert not adas[0]["error"] and "Pmin=? or Pmax=?" in adas[1]["error"]
    assert adas[1]["states"] == adas[0]["states"]
    assert len(read_results(tmp_path / "f.csv")) == len(rows) == 3 * 4
    # a model that cannot be built: active steering on a one-gain-set table
    rows = run_sweep([CHEAP[0]], tables=tiny_tables(gains=1), workers=1,
                     properties="safety")
    assert "3 steering gain sets" in [r for r in rows if r["system"] == "adas"][0]["error"]
    assert not [r for r in rows if r["system"] == "human"][0]["error"]


def test_local_processes_match_serial(serial_rows, tmp_path):
    rows = run_sweep(CHEAP, tables=TINY, workers=2, output=tmp_path / "p.csv")
    assert _values(rows) == _values(serial_rows)
    assert [_key(r) for r in rows] == [_key(r) for r in serial_rows]   # request order
    assert sorted(map(_key, read_results(tmp_path / "p.csv"))) == sorted(map(_key, rows))


def test_resume_drops_partial_line_and_incomplete_scenarios(serial_rows, tmp_path):
    out = tmp_path / "r.csv"
    run_sweep(CHEAP[:2], tables=TINY, workers=1, output=out)
    data = out.read_bytes()
    lines = data.split(b"\n")
    # keep the first scenario and a few complete plus one half-written row of the second
    cut = b"\n".join(lines[:1 + ROWS_PER_SCENARIO + 3]) + b"\n" + lines[
        1 + ROWS_PER_SCENARIO + 3][:17]
    out.write_bytes(cut)
    assert not read_results(out)[-1]["error"]             # reader ignores the partial line
    rows = run_sweep(CHEAP, tables=TINY, workers=1, output=out, resume=True)
    assert _values(rows) == _values(serial_rows)
    back = read_results(out)
    keys = [_key(r) for r in back]
    assert len(keys) == len(set(keys)) == len(CHEAP) * ROWS_PER_SCENARIO
    assert out.read_bytes().endswith(b"\n")
    # nothing left to do: a resume runs nothing and changes nothing
    before = out.read_bytes()
    again = run_sweep(CHEAP, tables=TINY, workers=1, output=out, resume=True)
    assert out.read_bytes() == before and _values(again) == _values(serial_rows)


_KILL_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_adas_sweep import tiny_tables
    from mcadas.adas.sweep import run_sweep
    scen = [(d, v0, 20, 40) for v0 in range(26, 35) for d in (1, 2, 3)]
    run_sweep(scen, tables=tiny_tables(), workers=int(sys.argv[2]), output=sys.argv[1],
              resume=True, progress=False)
""")


@pytest.mark.parametrize("workers", [1, 2])
def test_sigkill_then_resume_loses_and_duplicates_nothing(tmp_path, workers):
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT.format(tests=str(Path(__file__).parent)))
    out = tmp_path / "kill.csv"
    env = dict(os.environ, PYTHONPATH=str(SRC) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, str(script), str(out), str(workers)], env=env,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if out.exists() and out.read_bytes().count(b"\n") > 1 + 2 * ROWS_PER_SCENARIO:
                break
            if proc.poll() is not None:
                break
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)              # the worker processes too
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it was killed"
    before = read_results(out)
    done_before = {}
    for r in before:
        done_before.setdefault(_key(r)[:4], []).append(r)
    complete = {k: rs for k, rs in done_before.items() if len(rs) == ROWS_PER_SCENARIO}
    assert complete, "no scenario had finished before the kill"
    scen = [(d, v0, 20, 40) for v0 in range(26, 35) for d in (1, 2, 3)]
    rows = run_sweep(scen, tables=TINY, workers=1, output=out, resume=True)
    back = read_results(out)
    keys = [_key(r) for r in back]
    assert len(keys) == len(set(keys)) == len(scen) * ROWS_PER_SCENARIO
    # what had finished before the kill is kept byte for byte (same timings)
    kept = {_key(r): r for r in back}
    for rs in complete.values():
        for r in rs:
            assert kept[_key(r)] == r
    assert _values(rows) == _values(back)


def test_dask_local_cluster_same_results_and_resume(serial_rows, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        out = tmp_path / "d.csv"
        rows = run_sweep(CHEAP[:2], tables=TINY, client=client, output=out)
        assert _values(rows) == {k: v for k, v in _values(serial_rows).items()
                                 if k[:4] in CHEAP[:2]}
        rows = run_sweep(CHEAP, tables=TINY, client=cluster.scheduler_address, output=out,
                         resume=True)
        assert _values(rows) == _values(serial_rows)
        keys = [_key(r) for r in read_results(out)]
        assert len(keys) == len(set(keys)) == len(CHEAP) * ROWS_PER_SCENARIO


# ----------------------------------------------------------------------------- figures
def _row(system, d, v0, v1, x1, prop, value):
    return {"driver": d, "v0": v0, "v1": v1, "x1": x1, "system": system, "property": prop,
            "value": value, "error": ""}


def test_box_data_filter_ratio_cap_and_skips():
    from mcadas.adas.figures import box_data, liveness_filter

    rows = []
    # v0 = 20: scenario A first live at T=21, scenario B at T=25 -> m(20) = floor(23) = 23
    for (v1, x1, first) in ((15, 50, 21), (16, 50, 25)):
        for d in (1, 2, 3):
            t_first = first + (d - 1)                       # driver 1 is the earliest
            rows.append(_row("adas", d, 20, v1, x1, "Pmin=? [F crash]", 0.5))
            rows.append(_row("human", d, 20, v1, x1, "P=? [F crash]", 0.6))
            rows.append(_row("human", d, 20, v1, x1, "P=? [F x=500]", 0.4))
            for T in range(16, 27):
                live = 0.3 if T >= t_first else 0.0
                rows.append(_row("adas", d, 20, v1, x1, f"Pmax=? [F x=500 & t<{T}]",
                                 0.6 if T >= t_first else 0.0))
                rows.append(_row("human", d, 20, v1, x1, f"P=? [F x=500 & t<{T}]", live))
    # v0 = 30: never live -> m = 34 (kept for no T <= 26); Pmin crash = 1 there
    rows.append(_row("adas", 1, 30, 15, 50, "Pmin=? [F crash]", 1.0))
    rows.append(_row("adas", 1, 30, 15, 50, "Pmax=? [F x=500 & t<21]", 0.0))
    assert liveness_filter(rows, "adas") == {20: 23, 30: 34}
    assert box_data(rows, T=22)["liveness"] == {}          # 22 < m(20) = 23
    bd = box_data(rows, T=24)
    # ADAS zeta = 0.6 / (1 - 0.5) = 1.2 -> capped at 1; zero before the driver's first T
    assert bd["liveness"][("adas", 1)] == [1.0, 0.0]
    assert bd["liveness"][("human", 1)] == pytest.approx([0.75, 0.0])   # 0.3 / 0.4
    assert bd["safety"][("adas", 1)] == [0.5, 0.5, 1.0]
    assert ("adas", 1) in bd["safety"] and len(bd["safety"][("human", 2)]) == 2


def test_human_conditional_skipped_when_end_unreachable():
    from mcadas.adas.figures import box_data

    rows = [_row("human", 1, 20, 15, 50, "P=? [F crash]", 1.0),
            _row("human", 1, 20, 15, 50, "P=? [F x=500]", 0.0),
            _row("human", 1, 20, 15, 50, "P=? [F x=500 & t<21]", 0.0),
            _row("human", 2, 20, 15, 50, "P=? [F x=500]", 0.5),
            _row("human", 2, 20, 15, 50, "P=? [F x=500 & t<21]", 0.25)]
    assert box_data(rows, T=21)["liveness"] == {("human", 2): [0.5]}


def test_plots_write_images(tmp_path):
    pytest.importorskip("matplotlib")
    from mcadas.adas.figures import plot_boxes, plot_surface, surface_data

    rows = run_sweep(grid_scenarios("1,2", "30:31", "19:20", "40"), tables=TINY,
                     systems="both", properties="safety,liveness:21,end", workers=2)
    sd = surface_data(rows)
    assert set(sd) == {(s, d) for s in ("human", "adas") for d in (1, 2)}
    assert len(sd[("adas", 1)][0]) == 4
    plot_surface(rows, tmp_path / "s.png")
    plot_boxes(rows, tmp_path / "b.png", T=21)
    for f in ("s.png", "b.png"):
        assert (tmp_path / f).read_bytes()[:4] == b"\x89PNG"


# ----------------------------------------------------------------------------- CLI
def test_cli_sweep_plot_and_errors(tmp_path, capsys):
    from mcadas.adas.tablegen import save_tables
    from mcadas.cli import main

    tdir = save_tables(tiny_tables(), tmp_path / "tables")
    out = tmp_path / "c.csv"
    rc = main(["adas", "sweep", "--driver", "average,3", "--v0", "30:31", "--v1", "20",
               "--x1", "40", "--system", "human", "--tables", str(tdir), "--workers", "1",
               "-o", str(out)])
    assert rc == 0
    rows = read_results(out)
    assert len(rows) == 4 * N_PROPS["human"] and {r["system"] for r in rows} == {"human"}
    assert {(r["driver"], r["v0"]) for r in rows} == {(2, 30), (2, 31), (3, 30), (3, 31)}
    assert main(["adas", "sweep", "--sample", "2", "--seed", "3", "--driver", "1",
                 "--system", "human", "--properties", "safety", "--tables", str(tdir),
                 "--workers", "1", "-o", str(out), "--resume"]) == 0
    assert len(read_results(out)) == 4 * N_PROPS["human"] + 2
    scen = tmp_path / "s.csv"
    scen.write_text("v0,v1,x1_0,driver_type\n30,20,40,2\n")
    assert main(["adas", "sweep", "--scenarios", str(scen), "--system", "human",
                 "--tables", str(tdir), "--workers", "1", "-o", str(out), "--resume"]) == 0
    capsys.readouterr()
    assert main(["adas", "sweep", "--v0", "x", "-o", str(out)]) == 2
    assert "v0" in capsys.readouterr().err
    pytest.importorskip("matplotlib")
    assert main(["adas", "plot", "boxes", str(out), "-o", str(tmp_path / "b.png"),
                 "--T", "21"]) == 0
    assert (tmp_path / "b.png").exists()


def test_evaluate_small(tmp_path):
    pytest.importorskip("matplotlib")
    from mcadas.adas.evaluate import evaluate

    from mcadas.adas import Scenario

    ev = evaluate(tmp_path / "ev", tables=TINY, workers=2, n_random=1, seed=1,
                  grid=("all", "30:31", "20:21", "40"), progress=False,
                  liveness=[Scenario(2, 30, 20, 40), Scenario(3, 31, 21, 40)])
    for name in ("grid", "random", "surface", "boxes", "summary", "liveness",
                 "liveness_boxes"):
        assert ev.files[name].exists()
    assert "## Case Study 2: which liveness?" in ev.summary
    assert len(read_results(ev.files["grid"])) == 12 * ROWS_PER_SCENARIO
    assert "| average |" in ev.summary and "mean reduction" in ev.summary
    assert "## Time" in ev.files["summary"].read_text()


# ----------------------------------------------------------------------------- reference
def _ref_rows(name):
    with open(REF / "reference_values" / name, newline="") as fh:
        return list(csv.DictReader(fh))


def _spot(rows):
    out = {}
    for r in rows:
        assert not r["error"], r
        out[(r["system"], r["driver"], r["v0"], r["v1"], r["x1"],
             classify_property(r["property"]))] = r
    return out


#: cheap grid / box-plot scenarios (v0 high enough for small ADAS models)
GRID_SPOT = [(1, 30, 25, 50), (2, 25, 15, 50), (3, 28, 20, 50)]
BOX_SPOT = [(1, 29, 16, 63), (2, 30, 21, 14), (3, 31, 20, 43)]


@pytest.fixture(scope="module")
def spot_rows(shared_dir):
    tabs = REF / "tables"
    box_ref = {(int(r["driver_type"]), int(r["v0"]), int(r["v1"]), int(r["x1_0"])): r
               for r in _ref_rows("box_plots_48_scenarios.csv")}
    box = BOX_SPOT
    assert all(s in box_ref for s in box)
    scen = GRID_SPOT + box
    adas = run_sweep(scen, systems="adas", tables=tabs / "adas_v5", workers=2)
    human = run_sweep(scen, systems="human", tables=tabs / "human_final", workers=1)
    return _spot(adas + human), box


def _assert_grid_row(got, s, r):
    """The human's crash probability and model size, the ADAS Pmin and the ADAS liveness
    at t<16 of scenario ``s`` equal the published grid row ``r``."""
    h = got[("human",) + s + (("safety", None),)]
    assert h["value"] == pytest.approx(float(r["human_final_P_crash"]), abs=1e-6)
    assert (h["states"], h["transitions"]) == (int(r["human_final_states"]),
                                               int(r["human_final_transitions"]))
    a = got[("adas",) + s + (("safety", None),)]
    assert a["value"] == pytest.approx(float(r["adas_v5_Pmin_crash_repo"]), abs=1e-6)
    a16 = got[("adas",) + s + (("liveness", 16),)]
    assert a16["value"] == pytest.approx(float(r["adas_v5_Pmax_end_t<16_repo"]), abs=1e-6)


def test_spot_check_grid_against_reference(spot_rows):
    got, _ = spot_rows
    ref = {(int(r["driver_type"]), int(r["v0"]), int(r["v1"]), int(r["x1_0"])): r
           for r in _ref_rows("grid3d_x1_0_50.csv")}
    n = 0
    for s in GRID_SPOT:
        _assert_grid_row(got, s, ref[s])
        n += 1
    assert n == len(GRID_SPOT)


def test_spot_check_box_plots_against_reference(spot_rows):
    got, box = spot_rows
    ref = {(int(r["driver_type"]), int(r["v0"]), int(r["v1"]), int(r["x1_0"])): r
           for r in _ref_rows("box_plots_48_scenarios.csv")}
    for s in box:
        r = ref[s]
        h = got[("human",) + s + (("safety", None),)]
        assert h["value"] == pytest.approx(float(r["human_final_P_crash"]), abs=1e-6)
        assert h["states"] == int(r["human_final_states"])
        end = got[("human",) + s + (("end", None),)]["value"]
        a_crash = got[("adas",) + s + (("safety", None),)]["value"]
        assert a_crash == pytest.approx(float(r["adas_v5_Pmin_crash_repo"]), abs=1e-6)
        for T in range(16, 27):
            live = got[("human",) + s + (("liveness", T),)]["value"]
            assert live == pytest.approx(float(r[f"human_final_P_end_t<{T}"]), abs=1e-6)
            ref_cond = r[f"human_final_Pcond_t<{T}"]
            if end > 0:
                assert live / end == pytest.approx(float(ref_cond), abs=1e-6)
            a = got[("adas",) + s + (("liveness", T),)]["value"]
            assert a == pytest.approx(float(r[f"adas_v5_Pmax_end_t<{T}_repo"]), abs=1e-6)


def test_dataframe_with_pandas_and_a_clear_error_without(serial_rows, monkeypatch):
    from mcadas.adas.sweep import SweepResults, to_dataframe
    from mcadas.errors import MissingDependencyError

    pytest.importorskip("pandas", reason="pandas is in the test extra")
    assert isinstance(serial_rows, SweepResults)
    df = serial_rows.to_pandas()
    assert list(df.columns) == list(COLUMNS) and len(df) == len(serial_rows)
    assert df["value"].tolist() == [r["value"] for r in serial_rows]
    assert to_dataframe(serial_rows).equals(df)
    monkeypatch.setitem(sys.modules, "pandas", None)      # as if pandas were not installed
    with pytest.raises(MissingDependencyError, match="pip install pandas"):
        serial_rows.to_pandas()


def test_sweep_results_display(serial_rows):
    n = 3 * ROWS_PER_SCENARIO
    assert repr(serial_rows) == f"SweepResults({n} rows, 3 scenario(s), 0 failed)"
    html = serial_rows._repr_html_()
    assert html.count("<tr>") == 1 + 12 + 1 and f"{n - 12} more row(s)" in html
    assert serial_rows.to_array().shape == (n,)
    failed = run_sweep([(1, 30, 20, 9999)], tables=TINY, workers=1, properties="safety",
                       systems="human")
    assert len(failed.failed) == 1 and "1 failed" in repr(failed)


# ----------------------------------------------------------------------------- shared v0 models
#: three scenarios that differ only in v0 (one shared model per system) and one other driver
V0_ROW = [(1, 29, 20, 40), (1, 30, 20, 40), (1, 31, 20, 40), (2, 30, 20, 40)]


def test_scenarios_differing_only_in_v0_share_one_model():
    from mcadas.adas.executors import units

    props = resolve_properties()
    tasks = [(i, s, props, 0.1, 500, None) for i, s in enumerate(V0_ROW)]
    assert [[t[0] for t in u] for u in units(tasks)] == [[0, 1, 2], [3]]
    # robust bounds, or a property whose value belongs to the initial states: alone
    robust = {"confidence": 0.95, "correction": "bonferroni", "properties": {}}
    assert len(units([t[:5] + (robust,) for t in tasks])) == 4
    cond = {"human": ["P=? [F x=500 & t<21 || F x=500]"]}
    assert len(units([(i, s, cond, 0.1, 500, None) for i, s in enumerate(V0_ROW)])) == 4
    # the same v0 twice (21 and "21" are one scenario for run_sweep, not for units)
    assert len(units([(0, (1, 29, 20, 40), props, 0.1, 500, None),
                      (1, (1, "29", 20, 40), props, 0.1, 500, None)])) == 2


def test_shared_v0_model_rows_equal_each_scenarios_own_model():
    rows = run_sweep(V0_ROW, tables=TINY, workers=1, progress=False)
    assert len(rows) == len(V0_ROW) * ROWS_PER_SCENARIO
    for k, sc in enumerate(V0_ROW):
        s = Scenario(*sc)
        models = {"human": build_human_dtmc(s, TINY),
                  "adas": build_adas_mdp(s, TINY, Interventions(gamma=0.1))}
        for r in rows[k * ROWS_PER_SCENARIO:(k + 1) * ROWS_PER_SCENARIO]:
            assert (r["driver"], r["v0"], r["v1"], r["x1"]) == sc and not r["error"]
            m = models[r["system"]]
            assert (r["states"], r["transitions"], r["choices"]) == (
                m.n_states, m.n_transitions, m.n_choices)
            own = mcadas.check(m, r["property"])
            assert r["value"] == own.value          # the same arithmetic, bit for bit
            assert (r["lower"], r["upper"], r["accuracy"]) == (
                own.value_lower, own.value_upper, own.accuracy)


def test_union_model_parts_are_the_single_models():
    from mcadas.adas.batch import build_union, reachable_sizes

    scen = [Scenario(*sc) for sc in V0_ROW[:3]]
    for system in ("human", "adas"):
        u = build_union(system, scen, TINY)
        assert list(u.initial_states) == [0, 1, 2]
        assert u.n_states < sum(reachable_sizes(u, 3)[i][0] for i in range(3))
        for i, s in enumerate(scen):
            own = (build_human_dtmc(s, TINY) if system == "human"
                   else build_adas_mdp(s, TINY))
            assert reachable_sizes(u, 3)[i] == (own.n_states, own.n_choices,
                                                own.n_transitions)
    with pytest.raises(ValueError, match="differ only in v0"):
        build_union("adas", [Scenario(1, 30, 20, 40), Scenario(2, 30, 20, 40)], TINY)
    with pytest.raises(ValueError, match="distinct v0"):
        build_union("adas", [Scenario(1, 30, 20, 40)] * 2, TINY)


def test_per_state_properties():
    from mcadas.adas.batch import per_state
    from mcadas.pctl import parse_property

    yes = ["Pmin=? [F crash]", "P=? [F x=500 & t<21]", "P>0.5 [!crash U x=500]",
           "Pmax=? [F<=10 crash]", "R=? [F x=500]", "P=? [G !crash]"]
    no = ["P=? [F x=500 & t<21 || F x=500]", "filter(max, P=? [F crash])",
          "multi(Pmax=? [F crash], Pmax=? [F x=500])",
          "P=? [F P>0.5 [F crash]]", "S=? [crash]", "R=? [S]"]
    assert all(per_state(parse_property(t)) for t in yes)
    assert not any(per_state(parse_property(t)) for t in no)


def test_a_grid_row_with_shared_models_against_the_reference(shared_dir):
    """Three grid scenarios of one v1 (one shared model per system): the published values
    and model sizes of each."""
    tabs = REF / "tables"
    ref = {(int(r["driver_type"]), int(r["v0"]), int(r["v1"]), int(r["x1_0"])): r
           for r in _ref_rows("grid3d_x1_0_50.csv")}
    scen = [(2, v0, 15, 50) for v0 in (24, 25, 26)]
    got = _spot(run_sweep(scen, systems="adas", tables=tabs / "adas_v5", workers=1)
                + run_sweep(scen, systems="human", tables=tabs / "human_final", workers=1))
    for s in scen:
        _assert_grid_row(got, s, ref[s])


def test_case_study_2_in_worker_processes_gives_the_serial_rows():
    from mcadas.adas.liveness import study

    scen = [Scenario(2, 30, 20, 40), Scenario(3, 31, 21, 40), Scenario(1, 30, 20, 40)]
    one = study(scen, TINY, (20, 21), workers=1)
    two = study(scen, TINY, (20, 21), workers=2)
    assert [(r["driver"], r["v0"], r["T"]) for r in two] == [
        (s.driver, s.v0, T) for s in scen for T in (20, 21)]
    strip = [{k: v for k, v in r.items() if k != "seconds"} for r in one]
    assert [{k: v for k, v in r.items() if k != "seconds"} for r in two] == strip
    with pytest.raises(ValueError, match="workers"):
        study(scen, TINY, workers=0)
