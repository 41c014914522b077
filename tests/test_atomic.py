"""One atomic writer for the package (mcadas._atomic): permissions follow the umask, a failure
leaves neither a half-written target nor a temporary file, and no module writes files its own
way."""

import ast
import json
import os
import stat
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from mcadas._atomic import atomic_write, atomic_write_many, file_mode
from mcadas.errors import FormatError, UserError
from mcadas.models.io import save_model
from mcadas.models.model import Mdp

from adas_util import constant_tables

SRC = Path(__file__).resolve().parents[1] / "src" / "mcadas"


@pytest.fixture(params=[0o022, 0o027, 0o002])
def umask(request):
    old = os.umask(request.param)
    try:
        yield request.param
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def tiny_mdp() -> Mdp:
    P = sp.csr_matrix(np.array([[0, 1.0, 0], [0, 0, 1.0], [0, 0, 1.0], [0, 0, 1.0]]))
    return Mdp(P, group_starts=[0, 2, 3, 4], initial_states=[0],
               labels={"goal": np.array([False, False, True])})


def test_file_mode_is_0666_minus_umask(umask):
    assert file_mode() == 0o666 & ~umask


def test_bytes_text_and_writer(tmp_path, umask):
    atomic_write(tmp_path / "a.bin", b"\x00\x01")
    atomic_write(tmp_path / "b.txt", "héllo\n")
    atomic_write(tmp_path / "c.out", lambda fh: fh.write(b"xyz"))
    assert (tmp_path / "a.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.txt").read_bytes() == "héllo\n".encode()
    assert (tmp_path / "c.out").read_bytes() == b"xyz"
    for name in ("a.bin", "b.txt", "c.out"):
        assert mode(tmp_path / name) == 0o666 & ~umask
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "b.txt", "c.out"]


def test_replacing_an_existing_file_gives_the_umask_mode(tmp_path, umask):
    p = tmp_path / "x.txt"
    p.write_text("old")
    os.chmod(p, 0o600)
    atomic_write(p, "new")
    assert p.read_text() == "new" and mode(p) == 0o666 & ~umask


class Boom(Exception):
    pass


def test_failure_leaves_target_and_directory_unchanged(tmp_path):
    p = tmp_path / "keep.txt"
    p.write_text("original")

    def half(fh):
        fh.write(b"half of the new content")
        raise Boom

    with pytest.raises(Boom):
        atomic_write(p, half)
    assert p.read_text() == "original"
    assert [q.name for q in tmp_path.iterdir()] == ["keep.txt"]


def test_many_all_or_nothing(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("A0")

    def bad(fh):
        raise KeyboardInterrupt       # Ctrl-C in the middle counts too

    with pytest.raises(KeyboardInterrupt):
        atomic_write_many([(a, "A1"), (b, bad)])
    assert a.read_text() == "A0" and not b.exists()
    assert [q.name for q in tmp_path.iterdir()] == ["a.txt"]


def test_missing_directory_is_a_user_error_naming_it(tmp_path):
    with pytest.raises(FormatError, match="nodir.*does not exist"):
        atomic_write(tmp_path / "nodir" / "x.txt", "x")
    atomic_write(tmp_path / "made" / "x.txt", "x", mkdir=True)
    assert (tmp_path / "made" / "x.txt").read_text() == "x"


# ----------------------------------------------------------------------------- every writer
@pytest.mark.parametrize("ext,files", [(".npz", ["m.npz"]), (".drn", ["m.drn"]),
                                       (".tra", ["m.lab", "m.tra"])])
def test_model_files_follow_the_umask(tmp_path, umask, ext, files):
    save_model(tiny_mdp(), tmp_path / f"m{ext}")
    assert sorted(p.name for p in tmp_path.iterdir()) == files
    for f in files:
        assert mode(tmp_path / f) == 0o666 & ~umask, f


def test_scheduler_json_follows_the_umask(tmp_path, umask):
    from mcadas.cli import main

    save_model(tiny_mdp(), tmp_path / "m.npz")
    rc = main(["check", str(tmp_path / "m.npz"), 'Pmax=? [F "goal"]', "--scheduler",
               str(tmp_path / "s.json")])
    assert rc == 0
    assert mode(tmp_path / "s.json") == 0o666 & ~umask
    assert isinstance(json.loads((tmp_path / "s.json").read_text()), list)


def test_scheduler_into_missing_directory_is_exit_2(tmp_path, capsys):
    from mcadas.cli import main

    save_model(tiny_mdp(), tmp_path / "m.npz")
    rc = main(["check", str(tmp_path / "m.npz"), 'Pmax=? [F "goal"]', "--scheduler",
               str(tmp_path / "no" / "s.json")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("mcadas: error:") and "does not exist" in err


def test_tables_policy_cache_sweep_follow_the_umask(tmp_path, umask):
    from mcadas.adas import Scenario
    from mcadas.adas.cache import store_entry
    from mcadas.adas.synthesis import synthesize
    from mcadas.adas.sweep import run_sweep
    from mcadas.adas.tablegen import save_tables

    want = 0o666 & ~umask
    t = constant_tables(gains=3, crash=0.3, dx=150, vf=30, dt=6, acc=1, p1=0.5, p2=0.5)
    save_tables(t, tmp_path / "tables")
    for name in ("control_table.csv", "acc_table.csv", "dm_table.csv"):
        assert mode(tmp_path / "tables" / name) == want
    assert sorted(p.name for p in (tmp_path / "tables").iterdir()) == [
        "acc_table.csv", "control_table.csv", "dm_table.csv"]   # no .tmp left over
    r = synthesize(Scenario("average", 25, 15, 50), t, human=False)
    r.policy.to_csv(tmp_path / "policy.csv")
    assert mode(tmp_path / "policy.csv") == want
    assert store_entry(tmp_path / "cache" / "e.npz", {"k": 1}, {"a": np.arange(3)})
    assert mode(tmp_path / "cache" / "e.npz") == want
    run_sweep([(2, 25, 15, 50)], systems="human", properties="safety", tables=t,
              output=tmp_path / "s.csv", workers=1, progress=False)
    assert mode(tmp_path / "s.csv") == want


def test_figures_follow_the_umask_and_leave_no_temporary(tmp_path, umask):
    pytest.importorskip("matplotlib", reason="figures need matplotlib (the plot extra)")
    from mcadas.adas.figures import plot_boxes

    rows = [{"driver": 2, "v0": 25, "v1": 15, "x1": 50, "system": s, "property": p,
             "value": v, "error": ""}
            for s, p, v in (("human", "P=? [F crash]", 0.5), ("adas", "Pmin=? [F crash]", 0.2))]
    plot_boxes(rows, tmp_path / "b.png")
    assert mode(tmp_path / "b.png") == 0o666 & ~umask
    assert (tmp_path / "b.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["b.png"]


def test_save_tables_validates_before_writing(tmp_path):
    from mcadas.adas.tablegen import save_tables
    from mcadas.adas.tables import AccTable, Tables

    t = constant_tables(gains=1, crash=0.3, dx=150, vf=30, dt=6, acc=1, p1=0.5, p2=0.5)
    bad = Tables(t.control, AccTable(np.ones((10, 20), np.int64)), t.dm)
    with pytest.raises(UserError):
        save_tables(bad, tmp_path)
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- one writer
WRITERS = {"mkstemp", "NamedTemporaryFile", "replace", "rename", "write_text", "write_bytes",
           "savefig"}


def test_no_module_but_the_atomic_writer_writes_files_its_own_way():
    """os.replace/rename, mkstemp, Path.write_text/write_bytes and savefig appear only in
    mcadas/_atomic.py (and the two figure helpers that hand savefig to it:
    adas.plots.save_figure and results.plot_pareto)."""
    offenders = []
    for path in sorted(SRC.rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel == "_atomic.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Attribute) and node.attr in WRITERS:
                if node.attr == "replace" and not (isinstance(node.value, ast.Name)
                                                   and node.value.id == "os"):
                    continue          # str.replace / dataclasses.replace
                if node.attr == "savefig" and rel in ("adas/plots.py", "results.py"):
                    continue          # savefig into atomic_write's file object
                offenders.append(f"{rel}:{node.lineno} .{node.attr}")
    assert not offenders, offenders
