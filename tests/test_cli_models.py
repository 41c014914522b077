"""``mcadas info`` and ``mcadas convert``."""

import json
import subprocess
import sys

import pytest

from mcadas.cli import main
from mcadas.models.io import example_path, load_model

EXPLICIT = "reference/cbc_adas/explicit"


def run(capsys, *argv):
    rc = main(list(map(str, argv)))
    out, err = capsys.readouterr()
    return rc, out, err


def test_info_json_reference_mdp(capsys, shared_dir):
    rc, out, err = run(capsys, "info", shared_dir / EXPLICIT / "adas_v5_2_25_15_50" / "out.tra",
                       "--json")
    assert rc == 0 and err == ""
    d = json.loads(out)
    assert (d["type"], d["states"], d["choices"], d["transitions"]) == \
        ("mdp", 53868, 100972, 126331)
    assert d["initial_states"] == [0]
    # labels of the Storm export: 0=init 1=deadlock 2=crashed 3=end (README)
    assert set(d["labels"]) == {"init", "deadlock", "crashed", "end"}
    assert d["labels"]["init"] == 1
    assert d["variables"]["x"] == {"type": "int", "min": 0, "max": 500}
    assert d["variables"]["crashed"]["type"] == "bool"
    assert d["rewards"] == {}


def test_info_json_reference_dtmc(capsys, shared_dir):
    rc, out, _ = run(capsys, "info", shared_dir / EXPLICIT / "human_final_2_25_15_50" / "out.tra",
                     "--json")
    d = json.loads(out)
    assert rc == 0
    assert (d["type"], d["states"], d["transitions"], d["choices"]) == ("dtmc", 153, 168, 153)


def test_info_text_die(capsys):
    rc, out, _ = run(capsys, "info", example_path("die"))
    assert rc == 0
    assert "DTMC" in out and "states:          13" in out and "transitions:     20" in out
    assert "six (1)" in out and "done (6)" in out
    assert "coin_flips" in out and "s              int 0..7" in out


def test_info_reward_override_flags(capsys, tmp_path):
    (tmp_path / "m.tra").write_text("2 2\n0 1 1\n1 1 1\n")
    (tmp_path / "other.srew").write_text("2 1\n1 3\n")
    rc, out, _ = run(capsys, "info", tmp_path / "m.tra", "--srew", f"cost={tmp_path}/other.srew",
                     "--json")
    assert rc == 0
    assert json.loads(out)["rewards"] == {"cost": {"state": True, "action": False,
                                                   "nonzero_states": 1}}


def test_info_fixed_deadlocks(capsys, tmp_path):
    (tmp_path / "d.tra").write_text("3 1\n0 1 1\n")
    rc, out, _ = run(capsys, "info", tmp_path / "d.tra", "--json")
    assert rc == 0 and json.loads(out)["fixed_deadlocks"] == 2
    rc, _, err = run(capsys, "info", tmp_path / "d.tra", "--keep-deadlocks")
    assert rc == 2 and "deadlock" in err


@pytest.mark.parametrize("out_name", ["die.npz", "die.drn", "copy.tra"])
def test_convert_round_trip(capsys, tmp_path, out_name):
    rc, out, err = run(capsys, "convert", example_path("die"), tmp_path / out_name)
    assert rc == 0 and err == "" and "wrote" in out
    m = load_model(tmp_path / out_name)
    assert (m.n_states, m.n_transitions) == (13, 20)
    assert sorted(m.rewards) == ["coin_flips"]
    rc, _, err = run(capsys, "convert", example_path("die"), tmp_path / out_name)
    assert rc == 2 and "--force" in err
    assert run(capsys, "convert", example_path("die"), tmp_path / out_name, "--force")[0] == 0


def test_bad_file_exit_2_one_line_no_output(capsys, tmp_path):
    (tmp_path / "bad.tra").write_text("2 2\n0 1 1\n1 1 x\n")
    rc, out, err = run(capsys, "convert", tmp_path / "bad.tra", tmp_path / "out.npz")
    assert rc == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "bad.tra:3" in err and "'x'" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.tra"]


def test_bad_file_as_subprocess(tmp_path):
    """The real entry point: exit status 2, one stderr line, no traceback, nothing written."""
    (tmp_path / "bad.drn").write_text("@type: CTMC\n@model\n")
    r = subprocess.run([sys.executable, "-m", "mcadas", "convert", str(tmp_path / "bad.drn"),
                        str(tmp_path / "out.tra")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    assert "CTMC" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.drn"]


@pytest.mark.parametrize("argv, message", [
    (["info", "nope.tra"], "no such file"),
    (["info", "model.xyz"], "unknown model file extension"),
    (["convert", "IN", "out.csv"], "unknown model file extension '.csv'"),
])
def test_user_errors(capsys, argv, message):
    rc, out, err = run(capsys, *argv)
    assert rc == 2 and message in err and err.count("\n") == 1
