"""Reward-bounded reachability: mcadas's epoch unfolding against Storm (sound mode) on the QVBS
models whose published results are reward-bounded (``eajs`` ProbUtil, ``firewire`` deadline).

Both tools build the model from the same PRISM file and constants (mcadas natively, Storm with
``stormpy.build_model``); only the check is timed (best of ``--repeat``).  Columns: states,
epochs, mcadas seconds, Storm seconds, mcadas/Storm, both values and QVBS's published value.

Usage::

    python benchmarks/bench_reward_bounded.py [--repeat 1] [--large] [--shared DIR]
    python benchmarks/bench_reward_bounded.py --ring [--timeout 300] [--sizes 3000,30000]

``--large`` adds eajs N=4 (872k states) and firewire delay=36 with deadline 400.

``--ring``: random ring MDPs whose zero-reward part is large, cyclic and slowly mixing (at
every state a free random walk, +1 / -1 / stay with random probabilities and a failure rate
below 1e-5, or a jump forward by 1..50 that costs 1 and fails with probability 1/20; goal at
0, start opposite), ``Pmax``/``Pmin=? [F{"cost"}<=k "goal"]``.  Each check runs in a
subprocess of its own with a CPU-time limit: mcadas ("after"), mcadas with the cyclic MDP
epochs solved from scratch by the general solvers ("before", the code before the kept
factorisations) and Storm's sound engine on the same model (``to_stormpy``).  Columns:
CPU seconds (``>T`` when the limit was hit), value and bounds.
"""

from __future__ import annotations

import argparse
import json
import re
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

import mcadas

from _common import SHARED  # noqa: E402

_EAJS = 'Pmax=? [ F^{rew{"utilityLocal"}>=B} emptyBattery ]'
_FW = 'Pmin=? [ F^{rew{"time"}<=deadline} ((s1=8) & (s2=7)) | ((s1=7) & (s2=8)) ]'
CASES = [
    ("eajs N=2", "mdp/eajs/eajs.2.prism", {"energy_capacity": 100, "B": 5}, _EAJS,
     184 / 6561, False),
    ("eajs N=3", "mdp/eajs/eajs.3.prism", {"energy_capacity": 150, "B": 7}, _EAJS,
     6371108617 / 847288609443, False),
    ("firewire delay=3 dl=200", "mdp/firewire/firewire.false.prism",
     {"delay": 3, "deadline": 200}, _FW, 0.5, False),
    ("firewire delay=3 dl=800", "mdp/firewire/firewire.false.prism",
     {"delay": 3, "deadline": 800}, _FW, 31965 / 32768, False),
    ("firewire delay=36 dl=200", "mdp/firewire/firewire.false.prism",
     {"delay": 36, "deadline": 200}, _FW, 0.0, False),
    ("eajs N=4", "mdp/eajs/eajs.4.prism", {"energy_capacity": 200, "B": 9}, _EAJS,
     24193653284691620 / 1350851717672992089, True),
    ("firewire delay=36 dl=400", "mdp/firewire/firewire.false.prism",
     {"delay": 36, "deadline": 400}, _FW, 0.625, True),
]


def best(fn, repeat):
    out, t = None, float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        t = min(t, time.perf_counter() - t0)
    return t, out


def storm_check(path, consts, prop, repeat):
    try:
        import stormpy
    except ImportError:
        return None, None
    prog = stormpy.parse_prism_program(str(path))
    declared = {c.name for c in prog.constants}
    spec = ",".join(f"{k}={v}" for k, v in consts.items() if k in declared)
    prog = stormpy.io.instantiate_constants(prog, spec)[0] if spec else prog
    for k, v in consts.items():          # the property's own constants (eajs's B)
        if k not in declared:
            prop = re.sub(rf"\b{k}\b", str(v), prop)
    props = stormpy.parse_properties(prop, prog)
    model = stormpy.build_model(prog, props)
    env = stormpy.environments.sound()
    t, r = best(lambda: stormpy.model_checking(model, props[0], environment=env,
                                               only_initial_states=True), repeat)
    return t, float(r.at(model.initial_states[0]) if hasattr(r, "at")
                    else r.get_value(model.initial_states[0]))


def ring_mdp(n: int, seed: int = 0):
    """The random ring MDP of ``--ring`` (n + 1 states: the ring and an absorbing fail
    state)."""
    from mcadas.models import Mdp, RewardModel

    rng = np.random.default_rng(seed)
    s = np.arange(1, n)
    k = s.size
    p, q = rng.uniform(0.1, 0.45, k), rng.uniform(0.1, 0.45, k)
    eps = rng.uniform(0, 1e-5, k)
    jump = np.minimum(s + rng.integers(1, 51, k), n) % n
    rs = np.concatenate([[0], np.repeat(s, 2), [n]])
    R = rs.size
    walk = 1 + 2 * np.arange(k)
    row = np.concatenate([[0], np.repeat(walk, 4), np.repeat(walk + 1, 3), [R - 1]])
    col = np.concatenate([[0], np.stack([(s + 1) % n, s - 1, np.full(k, n), s], 1).ravel(),
                          np.stack([jump, np.full(k, n), s], 1).ravel(), [n]])
    prob = np.concatenate([[1.0], np.stack([p, q, eps, 1 - p - q - eps], 1).ravel(),
                           np.tile([0.5, 0.05, 0.45], k), [1.0]])
    cost = np.zeros(R)
    cost[walk + 1] = 1
    goal = np.zeros(n + 1, bool)
    goal[0] = True
    return Mdp.from_arrays(n + 1, rs, row, col, prob, initial_states=[n // 2],
                           labels={"goal": goal}, rewards={"cost": RewardModel(action=cost)})


RING_CASES = [(3000, 200, "max"), (3000, 200, "min"), (30000, 200, "max"),
              (30000, 200, "min")]


def _ring_one(n, k, opt, tool):
    """One check in this process; prints its CPU time and result as JSON."""
    m = ring_mdp(n)
    prop = f'P{opt}=? [F{{"cost"}}<={k} "goal"]'
    if tool == "storm":
        import stormpy

        from mcadas.interop import to_stormpy
        sm = to_stormpy(m)
        props = stormpy.parse_properties(prop)
        t0 = time.process_time()
        r = stormpy.model_checking(sm, props[0], environment=stormpy.environments.sound(),
                                   only_initial_states=True)
        v = float(r.get_value(sm.initial_states[0]))
        out = {"cpu": time.process_time() - t0, "value": v, "lower": v, "upper": v}
    else:
        if tool == "before":
            import mcadas.engine.reward_bounded as rb
            rb._policy_epochs = lambda st, env: None     # every epoch by solve_system
        t0 = time.process_time()
        r = mcadas.check(m, prop, progress="none")
        out = {"cpu": time.process_time() - t0, "value": r.value, "lower": r.value_lower,
               "upper": r.value_upper}
    print(json.dumps(out), flush=True)


def _limit_cpu(seconds):
    def f():
        resource.setrlimit(resource.RLIMIT_CPU, (seconds, seconds + 5))
    return f


def ring_main(args):
    sizes = {int(x) for x in args.sizes.split(",")} if args.sizes else None
    print(f"ring MDPs, CPU seconds (limit {args.timeout} s each)")
    print(f"{'states':>7s} {'k':>4s} {'opt':>4s} {'before':>8s} {'after':>8s} {'Storm':>8s} "
          f"{'before/after':>12s}  {'value':>14s} {'lower':>14s} {'upper':>14s} "
          f"{'Storm value':>14s}")
    for n, k, opt in RING_CASES:
        if sizes is not None and n not in sizes:
            continue
        res = {}
        for tool in ("after", "before", "storm"):
            try:
                run = subprocess.run([sys.executable, __file__, "--ring-one", str(n), str(k),
                                      opt, tool], capture_output=True, text=True,
                                     preexec_fn=_limit_cpu(args.timeout),
                                     timeout=4 * args.timeout + 60)
                line = run.stdout.strip().splitlines()[-1:] if run.returncode == 0 else []
                res[tool] = json.loads(line[0]) if line else None
            except subprocess.TimeoutExpired:
                res[tool] = None

        def cpu(tool):
            r = res[tool]
            return f"{r['cpu']:8.2f}" if r else f"{'>' + str(args.timeout):>8s}"
        a, b = res["after"], res["before"]
        ratio = f"{b['cpu'] / a['cpu']:12.1f}" if a and b else \
            (f"{'>' + format(args.timeout / a['cpu'], '.0f'):>12s}" if a else f"{'-':>12s}")
        val = (f"{a['value']:14.10g} {a['lower']:14.10g} {a['upper']:14.10g}" if a
               else f"{'-':>14s} {'-':>14s} {'-':>14s}")
        sv = f"{res['storm']['value']:14.10g}" if res["storm"] else f"{'-':>14s}"
        print(f"{n + 1:7d} {k:4d} {opt:>4s} {cpu('before')} {cpu('after')} {cpu('storm')} "
              f"{ratio}  {val} {sv}", flush=True)
    return 0


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--large", action="store_true")
    ap.add_argument("--shared", type=Path, default=SHARED)
    ap.add_argument("--ring", action="store_true", help="the random ring MDPs instead")
    ap.add_argument("--sizes", default="", help="--ring: only these ring sizes (3000,30000)")
    ap.add_argument("--timeout", type=int, default=300,
                    help="--ring: CPU seconds per check")
    ap.add_argument("--ring-one", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.ring_one:
        n, k, opt, tool = args.ring_one
        _ring_one(int(n), int(k), opt, tool)
        return 0
    if args.ring:
        return ring_main(args)
    root = args.shared / "qvbs-src" / "ahartmanns+qcomp" / "benchmarks"
    if not root.is_dir():
        print(f"QVBS sources not found at {root}", file=sys.stderr)
        return 1
    print(f"{'model':26s} {'states':>9s} {'epochs':>6s} {'mcadas s':>9s} {'Storm s':>8s} "
          f"{'x':>6s}  {'mcadas':>12s} {'Storm':>12s} {'published':>12s}")
    for title, rel, consts, prop, published, large in CASES:
        if large and not args.large:
            continue
        path = root / rel
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = mcadas.load_model(path, constants=consts)
        t, r = best(lambda: mcadas.check(model, prop, constants=consts), args.repeat)
        epochs = next((n.split()[0] for n in r.notes if "epochs over" in n), "?")
        ts, vs = storm_check(path, consts, prop, args.repeat)
        ratio = f"{t / ts:6.2f}" if ts else "     -"
        print(f"{title:26s} {model.n_states:9,d} {epochs:>6s} {t:9.2f} "
              f"{ts if ts is not None else float('nan'):8.2f} {ratio}  {r.value:12.10g} "
              f"{vs if vs is not None else float('nan'):12.10g} {published:12.10g}",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
