"""``mcadas adas build|verify|synthesize|simulate`` and the Case Study 1 default command."""

import csv
import json
import subprocess
import sys

import pytest

from mcadas.cli import main
from mcadas.models.io import load_model

TABLES = "reference/cbc_adas/tables"


def run(capsys, *argv):
    rc = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return rc, out, err


def run_exit(capsys, *argv):
    """Like run, but also for argparse errors (SystemExit)."""
    try:
        rc = main(list(map(str, argv)))
    except SystemExit as e:
        rc = e.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def human_dir(shared_dir):
    return shared_dir / TABLES / "human_final"


@pytest.fixture(scope="module")
def adas_dir(shared_dir):
    return shared_dir / TABLES / "adas_v5"


# ----------------------------------------------------------------------------- verify
def test_verify_json_headline(capsys, human_dir):
    rc, out, err = run(capsys, "adas", "verify", "--tables", human_dir, "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert {"value", "states", "transitions", "property", "time_s", "accuracy", "lower",
            "upper"} <= set(d)
    assert (d["states"], d["transitions"]) == (153, 168)
    assert d["value"] == pytest.approx(0.48879808, abs=1e-8)
    assert d["property"] == "P=? [F crash]" and d["accuracy"] == "exact"


@pytest.mark.parametrize("argv,states,transitions,value", [
    (["--driver", "cautious", "--v0", "21", "--v1", "30", "--x1", "20"], 305, 333,
     0.02318309171),
    (["--driver", "aggressive", "--v0", "27", "--v1", "22", "--x1", "66"], 396, None,
     0.3016544722),
    (["--driver", "1", "--v0", "27", "--v1", "22", "--x1", "66",
      "--property", "P=? [F x=500 & t<19]"], 396, None, 0.5908056801),
    (["--driver", "aggressive", "--v0", "27", "--v1", "22", "--x1", "66",
      "--property", "liveness:19"], 396, None, 0.5908056801),
])
def test_verify_thesis_values(capsys, human_dir, argv, states, transitions, value):
    rc, out, _ = run(capsys, "adas", "verify", "--tables", human_dir, "--json", *argv)
    d = json.loads(out)
    assert rc == 0 and d["states"] == states
    if transitions is not None:
        assert d["transitions"] == transitions
    assert d["value"] == pytest.approx(value, abs=1e-9)


def test_verify_text(capsys, human_dir):
    rc, out, _ = run(capsys, "adas", "verify", "--tables", human_dir, "-p", "safety")
    assert rc == 0
    assert "153 states, 168 transitions" in out and "0.48879808" in out


# ----------------------------------------------------------------------------- synthesize
def test_synthesize_json_and_policy(capsys, adas_dir, human_dir, tmp_path):
    pol = tmp_path / "policy.csv"
    rc, out, err = run(capsys, "adas", "synthesize", "--tables", adas_dir, "--human-tables",
                       human_dir, "--policy", pol, "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert {"value", "human_value", "states", "transitions", "choices", "time_s", "accuracy",
            "human_states", "build_s", "solve_s", "policy"} <= set(d)
    assert (d["states"], d["transitions"], d["choices"]) == (53868, 126331, 100972)
    assert d["value"] == pytest.approx(0.241970562, abs=1e-7)
    assert d["human_value"] == pytest.approx(0.48879808, abs=1e-8)
    assert d["human_states"] == 153
    rows = list(csv.DictReader(pol.open()))
    assert rows and rows[0]["state"] == "0" and rows[0]["action"] == "accel-1"
    assert d["policy"]["reachable_decision_states"] == len(rows)


def test_synthesize_liveness_and_text(capsys, adas_dir):
    rc, out, _ = run(capsys, "adas", "synthesize", "--tables", adas_dir, "--property",
                     "liveness:21", "--json")
    d = json.loads(out)
    assert rc == 0 and d["value"] == pytest.approx(0.75615121, abs=1e-7)
    assert d["property"] == "Pmax=? [F x = 500 & t < 21]"
    assert d["human_property"] == "P=? [F x = 500 & t < 21]"
    rc, out, _ = run(capsys, "adas", "synthesize", "--tables", adas_dir, "--driver",
                     "aggressive")
    assert rc == 0 and "0.42646896" in out and "(1,25,15,50)" in out
    assert "policy:" in out and "human alone" in out


def test_synthesize_without_steering_on_human_table(capsys, human_dir):
    rc, out, _ = run(capsys, "adas", "synthesize", "--tables", human_dir, "--interventions",
                     "suggest,accel", "--json")
    d = json.loads(out)
    assert rc == 0 and d["interventions"]["steer"] is False
    assert d["value"] <= d["human_value"] + 1e-12


# ----------------------------------------------------------------------------- build
def test_build_human_and_adas(capsys, adas_dir, human_dir, tmp_path):
    rc, out, _ = run(capsys, "adas", "build", "--tables", human_dir, "-o", tmp_path / "h.npz")
    assert rc == 0 and "153 states, 168 transitions" in out and out.count("\n") == 1
    m = load_model(tmp_path / "h.npz")
    assert (m.n_states, m.n_transitions, m.is_mdp) == (153, 168, False)
    rc, out, _ = run(capsys, "adas", "build", "--tables", adas_dir, "--assist", "-o",
                     tmp_path / "a.tra")
    assert rc == 0 and "53868 states, 100972 choices, 126331 transitions" in out
    m = load_model(tmp_path / "a.tra")
    assert (m.n_states, m.n_choices, m.n_transitions) == (53868, 100972, 126331)
    rc, out, _ = run(capsys, "adas", "build", "--tables", adas_dir, "--assist", "none",
                     "-o", tmp_path / "n.drn")
    m = load_model(tmp_path / "n.drn")
    assert rc == 0 and m.is_mdp and m.n_choices == m.n_states


# ----------------------------------------------------------------------------- simulate
def test_simulate_text_and_json(capsys, adas_dir, human_dir):
    rc, out, _ = run(capsys, "adas", "simulate", "--tables", adas_dir, "--human-tables",
                     human_dir, "--runs", "4000", "--seed", "1", "--json")
    d = json.loads(out)
    assert rc == 0 and d["runs"] == 4000
    for k, value in (("human", 0.48879808), ("adas", 0.241970562)):
        assert d[k]["model_value"] == pytest.approx(value, abs=1e-7)
        assert abs(d[k]["crash_rate"] - value) < 5 * d[k]["crash_se"] + 1e-9
        assert d[k]["mean_time_to_end"] == pytest.approx(20, abs=1)
    rc, out, _ = run(capsys, "adas", "simulate", "--tables", human_dir, "--system", "human",
                     "--runs", "100")
    assert rc == 0 and "human alone: crash rate" in out and "ADAS" not in out


def test_simulate_plot(capsys, adas_dir, human_dir, tmp_path):
    pytest.importorskip("matplotlib")
    png = tmp_path / "run.png"
    rc, out, _ = run(capsys, "adas", "simulate", "--tables", adas_dir, "--human-tables",
                     human_dir, "--runs", "20", "--plot", png)
    assert rc == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"figure written to {png}" in out


# ----------------------------------------------------------------------------- case study
def test_case_study_published_tables(capsys, adas_dir, human_dir, tmp_path):
    pytest.importorskip("matplotlib")
    png = tmp_path / "cs.png"
    rc, out, _ = run(capsys, "adas", "--tables", adas_dir, "--human-tables", human_dir,
                     "-o", png)
    assert rc == 0
    assert "0.4888" in out and "0.2420" in out
    assert "published 0.489" in out and "published 0.242" in out
    assert str(adas_dir) in out and str(human_dir) in out
    assert png.is_file() and png.stat().st_size > 10_000


def test_case_study_default_simulated_tables(capsys, sim_cache, tmp_path, monkeypatch):
    """The README's main command: no /work/shared, mcadas's own tables, figure in the cwd."""
    monkeypatch.setenv("MCADAS_CACHE_DIR", str(sim_cache))
    monkeypatch.chdir(tmp_path)
    rc, out, err = run(capsys, "adas")
    assert rc == 0
    assert "mcadas-simulated" in out and "published 0.489" in out
    line = [ln for ln in out.splitlines() if "human driver alone" in ln][0]
    value = float(line.split("=")[1].split()[0])
    assert abs(value - 0.48879808) <= 0.05
    from mcadas.adas.plots import have_matplotlib
    if have_matplotlib():
        assert (tmp_path / "case_study_1.png").is_file()
    else:
        assert "matplotlib is not installed" in out


def test_case_study_without_matplotlib(capsys, adas_dir, tmp_path, monkeypatch):
    import mcadas.adas.plots as plots

    monkeypatch.setattr(plots, "have_matplotlib", lambda: False)
    rc, out, _ = run(capsys, "adas", "--tables", adas_dir, "-o", tmp_path / "x.png")
    assert rc == 0 and "0.2420" in out
    assert [ln for ln in out.splitlines() if "matplotlib is not installed" in ln]
    assert not (tmp_path / "x.png").exists()


# ----------------------------------------------------------------------------- errors
@pytest.mark.parametrize("argv", [
    ["verify", "--driver", "reckless"],
    ["verify", "--v0", "99"],
    ["verify", "--x1", "0"],
    ["verify", "--property", "P=? [F crash"],
    ["verify", "--property", "P=? [F nosuchlabel]"],
    ["verify", "--property", "livenes:21"],
    ["verify", "--property", "liveness:abc"],
    ["verify", "--tables", "/nonexistent/tables"],
    ["synthesize", "--interventions", "brake"],
    ["synthesize", "--gamma", "1.5"],
    ["synthesize", "--property", "P=? [F crash]"],
    ["synthesize", "--property", "conditional-liveness:x"],
    ["build", "-o", "model.txt"],
    ["simulate", "--runs", "0"],
    ["simulate", "--system", "robot"],
    ["build"],
])
def test_bad_arguments_exit_2_one_line(capsys, argv, shared_dir):
    tables = ([] if "--tables" in argv or argv == ["build"]
              else ["--tables", str(shared_dir / TABLES / "adas_v5")])
    rc, out, err = run_exit(capsys, "adas", *argv, *tables)
    assert rc == 2, (out, err)
    lines = err.strip().splitlines()
    assert lines and "Traceback" not in err
    assert len([ln for ln in lines if "error" in ln]) == 1


def test_steering_needs_three_gain_sets(capsys, human_dir):
    rc, _, err = run(capsys, "adas", "synthesize", "--tables", human_dir)
    assert rc == 2 and "3 steering gain sets" in err and err.count("\n") == 1


def test_unwritable_policy_and_figure(capsys, adas_dir, tmp_path):
    pytest.importorskip("matplotlib")
    rc, _, err = run(capsys, "adas", "--tables", adas_dir, "-o",
                     tmp_path / "missing" / "dir" / "x.png")
    assert rc == 2 and "cannot write the figure" in err and "Traceback" not in err


def test_entry_point_subprocess(human_dir):
    p = subprocess.run([sys.executable, "-m", "mcadas", "adas", "verify", "--tables",
                        str(human_dir), "--json"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout)["states"] == 153
    p = subprocess.run([sys.executable, "-m", "mcadas", "adas", "verify", "--v0", "3"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and "v0" in p.stderr
