"""The CLI on PRISM-language models: mcadas check / build / info, --const, property files,
one-line errors with exit status 2 and nothing half-written."""

from __future__ import annotations

import json

import pytest

import mcadas
from mcadas.cli import main

MODEL = """dtmc
const double p;
const int N = 3;
module walk
  s : [0..N] init 0;
  [] s<N -> p : (s'=s+1) + 1-p : (s'=0);
  [] s=N -> true;
endmodule
rewards "steps" s<N : 1; endrewards
label "top" = s = N;
"""


@pytest.fixture
def model(tmp_path):
    path = tmp_path / "walk.pm"
    path.write_text(MODEL)
    return path


def test_check_with_property_file_and_constants(model, tmp_path, capsys):
    props = tmp_path / "walk.props"
    props.write_text('P=? [F "top"]\nR{"steps"}=? [F s = N]\n')
    assert main(["check", str(model), str(props), "--const", "p=0.5", "--json"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[0]["value"] == pytest.approx(1.0)
    # E[steps to 3 consecutive successes at p=1/2] = 2 + 4 + 8 = 14
    assert lines[1]["value"] == pytest.approx(14.0)


def test_build_writes_each_format(model, tmp_path, capsys):
    for ext in ("npz", "drn", "tra"):
        out = tmp_path / f"walk.{ext}"
        assert main(["build", str(model), "--const", "p=0.25", "-o", str(out)]) == 0
        assert "4 states" in capsys.readouterr().out
        m = mcadas.load_model(out)
        assert m.n_states == 4 and m.labels["top"].sum() == 1


def test_info_json(model, capsys):
    assert main(["info", str(model), "--const", "p=0.5", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert (d["type"], d["states"], d["transitions"]) == ("dtmc", 4, 7)
    assert d["variables"]["s"] == {"type": "int", "min": 0, "max": 3}


def test_errors_are_one_line_exit_2_nothing_written(tmp_path, capsys):
    bad = tmp_path / "bad.prism"
    bad.write_text("dtmc\nmodule m\n  s : [0..1];\n  [] s=0 -> (s'=2);\nendmodule\n")
    out = tmp_path / "bad.npz"
    assert main(["build", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "Traceback" not in err
    assert "bad.prism:4:3" in err and "outside its range [0..1]" in err
    assert not out.exists()
    bad.write_text("dtmc\nmodule m s : [0..1]; [] s=0 -> (s'=1) endmodule\n")
    assert main(["info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.prism:2:" in err and "syntax error" in err
    assert main(["build", str(tmp_path / "missing.prism"), "-o", str(out)]) == 2
    assert "cannot read the model" in capsys.readouterr().err
