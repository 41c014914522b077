"""`mcadas adas tables`: simulated tables written in the published format, loadable again."""

import json

from mcadas.adas.tables import load_tables
from mcadas.cli import main


def test_tables_command_writes_loadable_tables(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MCADAS_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "t"
    rc = main(["adas", "tables", "-o", str(out), "--runs", "4", "--seed", "3",
               "--gain-sets", "human"])
    assert rc == 0
    assert "34400 rows" in capsys.readouterr().out
    t = load_tables(out)                       # validates every row and the key order
    assert t.control.crash.shape == (2, 1, 43, 20, 20)
    # 4 runs per row: collision probabilities are multiples of 1/4
    assert ((t.control.crash * 4) % 1 == 0).all()
    rc = main(["adas", "verify", "--tables", str(out), "--json"])
    row = json.loads(capsys.readouterr().out)
    assert rc == 0 and 0.0 <= row["value"] <= 1.0 and row["states"] > 0


def test_tables_command_rejects_bad_runs(tmp_path, capsys):
    rc = main(["adas", "tables", "-o", str(tmp_path / "x"), "--runs", "0"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--runs" in err[0]
    assert not (tmp_path / "x").exists()
