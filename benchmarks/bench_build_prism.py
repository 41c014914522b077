"""Building PRISM-language models: mcadas's native builder vs Storm's (stormpy) on the same file
in the same run.

Each build runs in its own child process (one at a time, so peak memory is the child's own:
its ``VmHWM``), parse + explicit build only: mcadas ``mcadas.prism.load_prism``
(with state valuations), Storm ``stormpy.build_model`` with all labels and reward models (and
state valuations, so both build the same things).  Models: QVBS instances from 1e5 to 1e7
states and a generated ADAS scenario file with thousands of commands (one per lookup-table
row, ``mcadas adas build --prism``), or a synthetic table-driven file of the same shape.

    python benchmarks/bench_build_prism.py                # the default set
    python benchmarks/bench_build_prism.py --only consensus-6-2
    python benchmarks/bench_build_prism.py --full         # also 2e6 to 1e7 states (GBs)
    python benchmarks/bench_build_prism.py --list
    python benchmarks/bench_build_prism.py --check        # and the published results

Prints one line per model: states, the state count published in the benchmark's
``index.json`` for these constants, transitions, mcadas time and RSS, Storm time and RSS, the
ratios, mcadas's states per second, and the ratio of the two builds' CPU seconds (less
sensitive than wall time to other load on the machine).  A line ends with ``COUNTS DIFFER`` (and Storm's
counts) when mcadas's states, choices or transitions are not Storm's, and with
``INDEX.JSON DIFFERS`` when mcadas's state count is not the published one (index.json was
computed from the JANI translation for some models, e.g. firewire with the deadline in the
state: then Storm's count of the PRISM file is mcadas's).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import SHARED

QVBS = SHARED / "qvbs-src" / "ahartmanns+qcomp" / "benchmarks"
SRC = Path(__file__).resolve().parents[1] / "src"

# name, file (relative to QVBS), constants
MODELS = [
    ("crowds-5-10", "dtmc/crowds/crowds.prism", {"TotalRuns": 5, "CrowdSize": 10}),
    ("nand-20-4", "dtmc/nand/nand.prism", {"N": 20, "K": 4}),
    ("brp-2048-5", "dtmc/brp/brp.prism", {"N": 2048, "MAX": 5}),    # 12k thin BFS levels
    ("zeroconf-1000-4-f", "mdp/zeroconf/zeroconf.prism", {"N": 1000, "K": 4, "reset": False}),
    ("wlan-4", "mdp/wlan/wlan.4.prism", {"COL": 0}),
    ("firewire-f-36-200", "mdp/firewire/firewire.false.prism", {"delay": 36, "deadline": 200}),
    ("eajs-4", "mdp/eajs/eajs.4.prism", {"energy_capacity": 200, "B": 9}),
    ("consensus-6-2", "mdp/consensus/consensus.6.prism", {"K": 2}),
    ("csma-3-4", "mdp/csma/csma.3-4.prism", {}),
    ("wlan-5", "mdp/wlan/wlan.5.prism", {"COL": 0}),
    ("firewire-t-3-800", "mdp/firewire/firewire.true.prism", {"delay": 3, "deadline": 800}),
    ("firewire_dl-36-800", "mdp/firewire_dl/firewire_dl.prism", {"delay": 36, "deadline": 800}),
    ("wlan_dl-1", "mdp/wlan_dl/wlan_dl.1.prism", {"deadline": 80}),
    ("resource-gathering-1300", "mdp/resource-gathering/resource-gathering.pm",
     {"B": 1300, "GOLD_TO_COLLECT": 100, "GEM_TO_COLLECT": 100}),
]

# --full adds the instances from 2e6 to 1e7 states (several minutes and GBs each)
FULL = [
    ("brp-256-5", "dtmc/brp/brp.prism", {"N": 256, "MAX": 5}),      # 21k states, 1.5k levels
    ("brp-512-5", "dtmc/brp/brp.prism", {"N": 512, "MAX": 5}),      # 41k states, 3k levels
    ("brp-1024-5", "dtmc/brp/brp.prism", {"N": 1024, "MAX": 5}),    # 83k states, 6k levels
    # brp beyond index.json's instances (N <= 64): levels that repeat with a shift, guessed
    ("brp-8192-5", "dtmc/brp/brp.prism", {"N": 8192, "MAX": 5}),    # 664k states, 49k levels
    ("brp-16384-5", "dtmc/brp/brp.prism", {"N": 16384, "MAX": 5}),  # 1.3M states
    ("brp-32768-5", "dtmc/brp/brp.prism", {"N": 32768, "MAX": 5}),  # 2.7M states
    ("brp-65536-5", "dtmc/brp/brp.prism", {"N": 65536, "MAX": 5}),  # 5.3M states, 393k levels
    ("eajs-3", "mdp/eajs/eajs.3.prism", {"energy_capacity": 150, "B": 7}),   # 143k states
    ("crowds-5-20", "dtmc/crowds/crowds.prism", {"TotalRuns": 5, "CrowdSize": 20}),
    ("eajs-5", "mdp/eajs/eajs.5.prism", {"energy_capacity": 250, "B": 11}),
    ("nand-60-1", "dtmc/nand/nand.prism", {"N": 60, "K": 1}),
    ("wlan-6", "mdp/wlan/wlan.6.prism", {"COL": 0}),
    ("firewire-t-36-200", "mdp/firewire/firewire.true.prism", {"delay": 36, "deadline": 200}),
    ("eajs-6", "mdp/eajs/eajs.6.prism", {"energy_capacity": 300, "B": 13}),
    ("nand-60-2", "dtmc/nand/nand.prism", {"N": 60, "K": 2}),
    ("crowds-6-20", "dtmc/crowds/crowds.prism", {"TotalRuns": 6, "CrowdSize": 20}),
    ("wlan_dl-4", "mdp/wlan_dl/wlan_dl.4.prism", {"deadline": 80}),
]

_CHILD = r"""
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
tool, path, consts = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
if tool == "mcadas":
    from mcadas.prism import load_prism
    # the parser's generated tables are a module like any other: imported (as Storm's
    # parser is loaded) before the clock starts; building the parser from them is timed
    import mcadas.prism._lark_tables  # noqa: F401
    import mcadas.prism.builder  # noqa: F401
else:
    import stormpy
t0 = time.perf_counter()      # module imports excluded for both; building mcadas's parser
                              # from its tables is included
c0 = time.process_time()
if tool == "mcadas":
    m = load_prism(path, consts)
    out = {"states": m.n_states, "choices": m.n_choices, "transitions": m.n_transitions}
else:
    prog = stormpy.parse_prism_program(path)
    undefined = {c.name for c in prog.constants if not c.defined}
    consts = {k: v for k, v in consts.items() if k in undefined}   # B etc. are property constants
    if consts:
        spec = ",".join(f"{k}={str(v).lower() if isinstance(v, bool) else v}"
                        for k, v in consts.items())
        prog = stormpy.io.instantiate_constants(prog, spec)[0]
    opts = stormpy.BuilderOptions(build_full=True)
    opts.set_build_state_valuations()
    opts.set_build_choice_labels(True)
    opts.set_build_all_labels()
    opts.set_build_all_reward_models()
    m = stormpy.build_model(prog, options=opts)
    out = {"states": m.nr_states, "choices": m.nr_choices, "transitions": m.nr_transitions}
out["seconds"] = time.perf_counter() - t0
out["cpu"] = time.process_time() - c0
# peak RSS of this process: VmHWM (ru_maxrss would carry over the parent's peak at the fork,
# which survives exec on Linux)
try:
    with open("/proc/self/status") as f:
        out["rss_mb"] = next(int(x.split()[1]) for x in f if x.startswith("VmHWM:")) / 1024
except (OSError, StopIteration):
    out["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
if tool == "mcadas" and len(sys.argv) > 4:      # --check: the published results
    import math
    import mcadas
    from mcadas.pctl.parser import parse_properties
    props_path, published = sys.argv[4], json.loads(sys.argv[5])
    lines = [ln.split("//")[0].strip() for ln in open(props_path).read().splitlines()]
    defs = "\n".join(ln for ln in lines if ln.startswith(("const ", "label ", "formula ")))
    checks = {}
    for ln in lines:
        if not ln.startswith('"') or ln[1:ln.index('"', 1)] not in published:
            continue
        name = ln[1:ln.index('"', 1)]
        want = published[name]
        try:
            pf = parse_properties(defs + "\n" + ln + "\n", constants=consts)
            got = mcadas.check(m, pf[0].node,
                               constants=pf.constant_values(consts) or None).value
        except Exception as e:      # refused: reported with the reason
            why = str(e).split("; ", 1)[-1].split(" in '")[0]
            checks[name] = f"refused: {why[:80]}"
            continue
        if isinstance(want, str):
            want = math.inf if want in ("inf", "\u221e", "Infinity") else float(want)
        ok = got == want if isinstance(want, bool) or math.isinf(want) else \
            abs(got - want) <= 1e-6 * abs(want) + 1e-300
        checks[name] = f"{'ok' if ok else 'MISMATCH'} {got:.10g}" + \
            ("" if ok else f" (published {want:.10g})")
    out["checks"] = checks
print(json.dumps(out))
"""


def run_child(tool, path, consts, timeout, check=None):
    """The child's JSON line; ``check`` = (properties file, {property: published value})
    also checks those properties on mcadas's model (not part of the build time)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    extra = [str(check[0]), json.dumps(check[1])] if check else []
    try:
        p = subprocess.run([sys.executable, "-c", _CHILD, tool, str(path), json.dumps(consts),
                            *extra],
                           capture_output=True, text=True, timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout {timeout}s"}
    if p.returncode != 0:
        return {"error": (p.stderr.strip().splitlines() or ["?"])[-1][:120]}
    return json.loads(p.stdout.strip().splitlines()[-1])


def index_instance(rel: str, consts: dict):
    """(states or None, properties file, {property: published value}) of ``rel`` (relative
    to QVBS) for ``consts`` in its ``index.json``; (None, None, {}) without one."""
    path = QVBS / Path(rel).parent / "index.json"
    try:
        sys.set_int_max_str_digits(0)     # some results are exact fractions of huge integers
        files = json.loads(path.read_text())["files"]
    except (OSError, ValueError, KeyError, AttributeError):
        return None, None, {}
    for f in files:
        if Path(rel).name not in f.get("original-file", []):
            continue
        props = [p for p in f["original-file"] if p != Path(rel).name]
        for inst in f.get("open-parameter-values", []):
            if {v["name"]: v["value"] for v in inst.get("values", [])} == consts:
                st = inst.get("states", [])
                results = {}
                for r in inst.get("results", []):
                    v = r["value"]
                    if isinstance(v, dict):
                        v = int(v["num"]) / int(v["den"]) if "num" in v else float(v["approx"])
                    results[r["property"]] = v
                return (st[0]["number"] if st else None,
                        QVBS / Path(rel).parent / props[0] if props else None, results)
    return None, None, {}


def scenario_file(folder: Path) -> Path:
    """The ADAS MDP of the headline scenario written by ``mcadas adas build --prism``, or, if
    that is not available, a synthetic table-driven file with 13,000 commands."""
    out = folder / "scenario.nm"
    try:
        from mcadas.cli import main
        tables = SHARED / "reference" / "cbc_adas" / "tables" / "adas_v5"
        extra = ["--tables", str(tables)] if tables.is_dir() else []
        rc = main(["adas", "build", "--driver", "average", "--v0", "25", "--v1", "15",
                   "--x1", "50", "--assist", "--prism", str(out), *extra])
        if rc == 0 and out.exists():
            return out
    except SystemExit:
        pass
    except Exception:  # noqa: BLE001 - fall back to the synthetic file
        pass
    return synthetic_scenario(folder / "synthetic.nm", 13_000)


def synthetic_scenario(path: Path, n_commands: int) -> Path:
    """A lookup-table-shaped MDP: one command per (mode, lane, dist, v) row, like the
    generated ADAS files (guards that are conjunctions of equalities)."""
    lines = ["mdp", "module car", "  mode : [1..2] init 1;", "  lane : [1..2] init 1;",
             "  dist : [0..80] init 40;", "  v : [15..34] init 25;", "  crashed : bool;",
             "  t : [0..40] init 0;"]
    k = 0
    for mode in (1, 2):
        for lane in (1, 2):
            for dist in range(1, 81):
                for v in range(15, 35):
                    if k >= n_commands:
                        break
                    p = ((dist * 7 + v * 3) % 90 + 5) / 100
                    nd = max(0, dist - (v - 15) // 5 - 1)
                    nv = min(34, max(15, v + (1 if dist > 40 else -1)))
                    lines.append(
                        f"  [a{mode}] mode={mode} & lane={lane} & !crashed & dist={dist} & "
                        f"v={v} & t<40 -> {p:.2f} : (dist'={nd}) & (v'={nv}) & (t'=t+1) & "
                        f"(mode'={3 - mode}) + {1 - p:.2f} : (lane'={3 - lane}) & "
                        f"(t'=t+1) & (crashed'={'true' if dist < 3 else 'false'});")
                    k += 1
    lines.append("endmodule")
    lines.append('label "crash" = crashed;')
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", help="model name(s) to run")
    ap.add_argument("--skip-storm", action="store_true")
    ap.add_argument("--timeout", type=float, default=1800)
    ap.add_argument("--full", action="store_true",
                    help="also the instances from 2e6 to 1e7 states (minutes and GBs each)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--check", action="store_true",
                    help="also check the properties with a published result on mcadas's "
                         "model (after the timed build and the memory reading) and print got/published")
    args = ap.parse_args(argv)
    models = MODELS + FULL if args.full or args.only else MODELS
    if args.list:
        for name, f, c in MODELS + FULL:
            print(name, f, c, "(--full)" if (name, f, c) in FULL else "")
        return 0
    if not QVBS.is_dir():
        print(f"QVBS sources not found at {QVBS}", file=sys.stderr)
        return 1
    todo = [(n, QVBS / f, c, index_instance(f, c)) for n, f, c in models
            if not args.only or n in args.only]
    with tempfile.TemporaryDirectory() as d:
        if not args.only or "scenario" in args.only:
            todo.append(("scenario", scenario_file(Path(d)), {}, (None, None, {})))
        print(f"{'model':<23} {'states':>10} {'index.json':>10} {'trans':>11} {'mcadas s':>9} "
              f"{'MB':>7} {'Storm s':>9} {'MB':>7} {'time x':>7} {'mem x':>6} {'states/s':>10} "
              f"{'cpu x':>6}")
        for name, path, consts, (published, props, results) in todo:
            a = run_child("mcadas", path, consts, args.timeout,
                          (props, results) if args.check and props and results else None)
            b = {"error": "skipped"} if args.skip_storm else \
                run_child("storm", path, consts, args.timeout)
            if "error" in a:
                print(f"{name:<23} mcadas: {a['error']}")
                continue
            same = "" if "error" in b or (b["states"], b["choices"], b["transitions"]) == \
                (a["states"], a["choices"], a["transitions"]) else \
                f"  COUNTS DIFFER (Storm {b['states']:,} / {b['choices']:,} / " \
                f"{b['transitions']:,})"
            if published is not None and published != a["states"]:
                same += "  INDEX.JSON DIFFERS" + \
                    (" (Storm's count is mcadas's)" if "error" not in b and not same else "")
            pub = f"{published:>10,}" if published is not None else f"{'-':>10}"
            st = f"{b['seconds']:9.2f} {b['rss_mb']:7.0f} {a['seconds'] / b['seconds']:7.2f} " \
                 f"{a['rss_mb'] / b['rss_mb']:6.2f}" if "error" not in b else \
                f"{b['error'][:33]:>33}"
            cpu = f" {a['cpu'] / b['cpu']:6.2f}" if "error" not in b and b.get("cpu") else ""
            print(f"{name:<23} {a['states']:>10,} {pub} {a['transitions']:>11,} "
                  f"{a['seconds']:9.2f} "
                  f"{a['rss_mb']:7.0f} {st} {a['states'] / a['seconds']:10,.0f}{cpu}{same}",
                  flush=True)
            for prop, outcome in a.get("checks", {}).items():
                print(f"    {prop}: {outcome}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
