"""File formats: npz, PRISM explicit, Storm DRN (reading, writing, errors)."""

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from mcadas import Dtmc, FormatError, Mdp, RewardModel, UserError, Valuations
from mcadas.models.io import (example_path, load_model, read_drn, read_npz, save_model,
                              write_drn, write_npz, write_prism_explicit)

EXPLICIT = "reference/cbc_adas/explicit"


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# ----------------------------------------------------------------------------- models
def small_mdp() -> Mdp:
    """3 states; state 0 has choices 'a' (-> 1) and 'b' (1/2 -> 1, 1/2 -> 2)."""
    P = sp.csr_matrix(np.array([[0, 1, 0], [0, 0.5, 0.5], [0, 1, 0], [0, 0, 1]]))
    return Mdp(P, group_starts=[0, 2, 3, 4], initial_states=[0],
               labels={"goal": np.array([False, False, True])},
               rewards={"cost": RewardModel(state=np.array([1.0, 0, 0]),
                                            action=np.array([2.0, 3.0, 0, 0])),
                        "steps": RewardModel(state=np.array([1.0, 1, 0]))},
               valuations=Valuations(("x", "done"), {"x": np.array([0, -1, 7]),
                                                     "done": np.array([False, False, True])}),
               action_labels=np.array(["a", "b", None, "loop"], dtype=object))


def assert_same(m1, m2):
    assert m1.kind == m2.kind
    assert m1.n_states == m2.n_states and m1.n_choices == m2.n_choices
    assert np.array_equal(m1.group_starts, m2.group_starts)
    assert abs(m1.transitions - m2.transitions).toarray().max(initial=0) < 1e-15
    assert np.array_equal(m1.transitions.indices, m2.transitions.indices)
    assert np.array_equal(m1.initial_states, m2.initial_states)
    assert {k: v.tolist() for k, v in m1.labels.items() if v.any()} == \
        {k: v.tolist() for k, v in m2.labels.items() if v.any()}
    assert set(m1.rewards) == set(m2.rewards)
    for k in m1.rewards:
        a, b = m1.rewards[k], m2.rewards[k]
        for x, y in ((a.state, b.state), (a.action, b.action)):
            assert (x is None) == (y is None), k
            if x is not None:
                assert np.allclose(x, y, rtol=0, atol=1e-15)


# ----------------------------------------------------------------------------- example
def test_shipped_die_example():
    m = load_model(example_path("die"))
    assert isinstance(m, Dtmc)
    # Knuth-Yao die: 7 coin states + 6 final states; 7*2 coin transitions + 6 self-loops
    assert (m.n_states, m.n_transitions) == (13, 20)
    assert np.flatnonzero(m.labels["done"]).tolist() == [7, 8, 9, 10, 11, 12]
    assert np.flatnonzero(m.labels["six"]).tolist() == [12]
    assert m.rewards["coin_flips"].state.tolist() == [1] * 7 + [0] * 6
    assert m.valuations.row(12) == {"s": 7, "d": 6}
    assert m.transitions[3, 1] == 0.5 and m.transitions[3, 7] == 0.5
    assert m.n_fixed_deadlocks == 0


def test_unknown_example_lists_known():
    with pytest.raises(UserError, match="die"):
        example_path("nope")


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("ext", [".npz", ".tra", ".drn"])
def test_round_trip_mdp(tmp_path, ext):
    m = small_mdp()
    save_model(m, tmp_path / f"m{ext}")
    m2 = load_model(tmp_path / f"m{ext}")
    assert_same(m, m2)
    assert m2.action_labels.tolist() == ["a", "b", None, "loop"]
    assert m2.valuations.names == ("x", "done")
    assert m2.valuations["x"].tolist() == [0, -1, 7]
    assert m2.valuations["done"].tolist() == [False, False, True]


@pytest.mark.parametrize("ext", [".npz", ".tra", ".drn"])
def test_round_trip_die(tmp_path, ext):
    m = load_model(example_path("die"))
    save_model(m, tmp_path / f"die{ext}")
    assert_same(m, load_model(tmp_path / f"die{ext}"))


def test_prism_writer_file_names(tmp_path):
    written = write_prism_explicit(small_mdp(), tmp_path / "m.tra")
    assert sorted(p.name for p in written) == ["m.cost.srew", "m.cost.trew", "m.lab", "m.sta",
                                               "m.steps.srew", "m.tra"]
    # action rewards become per-transition rewards: choice 1 of state 0 has reward 3 on
    # both of its transitions, so that sum_t P*r = 3
    lines = (tmp_path / "m.cost.trew").read_text().split("\n")
    assert lines[0] == "3 4 3"
    assert lines[1:4] == ["0 0 1 2.0", "0 1 1 3.0", "0 1 2 3.0"]
    tra = (tmp_path / "m.tra").read_text().split("\n")
    assert tra[0] == "3 4 5" and tra[1] == "0 0 1 1.0 a" and tra[4] == "1 0 1 1.0"


def test_npz_has_no_object_arrays_and_is_versioned(tmp_path):
    write_npz(small_mdp(), tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz", allow_pickle=False) as z:
        assert int(z["format_version"]) == 1
        assert all(z[k].dtype != object for k in z.files)
        assert z["action_labels"].dtype.kind == "U"


def test_npz_unknown_version_refused(tmp_path):
    write_npz(small_mdp(), tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as z:
        arrays = {k: z[k] for k in z.files}
    arrays["format_version"] = np.int64(99)
    np.savez(tmp_path / "v99.npz", **arrays)
    with pytest.raises(FormatError, match="format_version 99 is not supported"):
        read_npz(tmp_path / "v99.npz")


@pytest.mark.parametrize("content, message", [
    (b"not a zip", r"not an \.npz file \(no zip archive\)"),
    (b"", r"not an \.npz file"),
    (b"\x93NUMPY\x01\x00garbage", r"a single \.npy array"),
    (b"PK\x03\x04truncated zip", r"corrupt \.npz file"),
    (None, "missing array"),
])
def test_npz_bad_files(tmp_path, content, message):
    p = tmp_path / "bad.npz"
    if content is None:
        np.savez(p, format_version=np.int64(1), kind=np.array("dtmc"))
    else:
        p.write_bytes(content)
    with pytest.raises(FormatError, match=message):
        read_npz(p)


def test_npz_rejects_pickles(tmp_path):
    p = tmp_path / "obj.npz"
    np.savez(p, format_version=np.array([{"x": 1}], dtype=object))
    with pytest.raises(FormatError, match="never loads") as e:
        read_npz(p)
    assert "allow_pickle" not in str(e.value) and "pickle.load" not in str(e.value)


@pytest.mark.parametrize("content", [b"garbage\n", bytes(range(256)) * 4,
                                     b"\x93NUMPY\x01\x00\x76\x00{'descr': '|O'}"])
def test_garbage_npz_never_suggests_unpickling(tmp_path, capsys, content):
    from mcadas.cli import main

    p = tmp_path / "g.npz"
    p.write_bytes(content)
    rc = main(["info", str(p)])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith(f"mcadas: error: {p}: ") and err.count("\n") == 1
    assert "pickle" not in err.lower()


# ----------------------------------------------------------------------------- PRISM explicit
def test_reference_sizes(shared_dir):
    h = load_model(shared_dir / EXPLICIT / "human_final_2_25_15_50" / "out.tra")
    assert (h.kind, h.n_states, h.n_transitions) == ("dtmc", 153, 168)
    a = load_model(shared_dir / EXPLICIT / "adas_v5_2_25_15_50" / "out.tra")
    assert (a.kind, a.n_states, a.n_choices, a.n_transitions) == ("mdp", 53868, 100972, 126331)


def test_reference_labels_and_valuations_match_files(shared_dir):
    d = shared_dir / EXPLICIT / "human_final_2_25_15_50"
    m = load_model(d / "out.tra")
    # independent line-by-line reading of the .lab and .sta files
    lab = (d / "out.lab").read_text().split("\n")
    names = dict(re.findall(r'(\d+)="([^"]*)"', lab[0]))
    expect = {nm: set() for nm in names.values()}
    for line in lab[1:]:
        if line.strip():
            s, ids = line.split(":")
            for i in ids.split():
                expect[names[i]].add(int(s))
    for nm, states in expect.items():
        assert set(np.flatnonzero(m.labels[nm]).tolist()) == states
    sta = (d / "out.sta").read_text().split("\n")
    assert m.valuations.names == tuple(sta[0].strip("()").split(","))
    s, vals = sta[5].split(":")
    parsed = [v == "true" if v in ("true", "false") else int(v)
              for v in vals.strip("()").split(",")]
    assert list(m.valuations.row(int(s)).values()) == parsed
    assert m.initial_states.tolist() == [0]


def test_reference_transition_rewards_reduced_per_choice(shared_dir):
    d = shared_dir / EXPLICIT / "adas_v5_L400_lane_penalising_1_30_22_50"
    m = load_model(d / "out.tra")
    assert set(m.rewards) == {"default"}
    rm = m.rewards["default"]
    assert rm.state is not None and not rm.state.any()  # "27862 0": no state rewards
    # independent reduction: sum over t of P(s,c,t) * r(s,c,t), in plain Python
    prob = {}
    for line in (d / "out.tra").read_text().split("\n")[1:]:
        if line.strip():
            s, c, t, p = line.split()[:4]
            prob[(int(s), int(c), int(t))] = float(p)
    expect = {}
    for line in (d / "out.trew").read_text().split("\n")[1:]:
        if line.strip():
            s, c, t, r = line.split()
            key = (int(s), int(c))
            expect[key] = expect.get(key, 0.0) + prob[(int(s), int(c), int(t))] * float(r)
    got = {(int(m.row_state[r]), int(r - m.group_starts[m.row_state[r]])): v
           for r, v in zip(np.flatnonzero(rm.action), rm.action[rm.action != 0])}
    assert got.keys() == expect.keys()
    assert max(abs(got[k] - expect[k]) for k in got) < 1e-12


def test_named_reward_files_and_comment_header(tmp_path):
    write(tmp_path / "m.tra", "2 2\n0 1 1\n1 1 1\n")
    write(tmp_path / "m.srew", "2 1\n0 4\n")                       # unnamed -> "default"
    write(tmp_path / "m.time.srew", "0 1\n1 1\n")                  # Storm style, no header
    write(tmp_path / "m.x.trew", '# Reward structure "energy"\n2 1\n0 1 2.5\n')
    m = load_model(tmp_path / "m.tra")
    assert sorted(m.rewards) == ["default", "energy", "time"]
    assert m.rewards["default"].state.tolist() == [4, 0]
    assert m.rewards["time"].state.tolist() == [1, 1]
    assert m.rewards["energy"].action.tolist() == [2.5, 0]
    # explicit overrides replace discovery
    m2 = load_model(tmp_path / "m.tra", state_rewards={"w": tmp_path / "m.srew"},
                    transition_rewards=[])
    assert sorted(m2.rewards) == ["w"]


def test_storm_tra_and_lab_variants(tmp_path):
    write(tmp_path / "s.tra", "mdp\n0 0 1 0.5\n0 0 2 0.5\n0 1 0 1\n1 0 1 1\n2 0 2 1\n")
    write(tmp_path / "s.lab", "#DECLARATION\ninit goal goal2\n#END\n0 init\n2 goal goal2\n")
    m = load_model(tmp_path / "s.tra")
    assert (m.kind, m.n_states, m.n_choices, m.n_transitions) == ("mdp", 3, 4, 5)
    assert np.flatnonzero(m.labels["goal"]).tolist() == [2]
    assert np.flatnonzero(m.labels["goal2"]).tolist() == [2]
    assert m.initial_states.tolist() == [0]
    write(tmp_path / "d.tra", "dtmc\n0 1 1\n1 0 0.25\n1 1 0.75\n")
    d = load_model(tmp_path / "d.tra")
    assert (d.kind, d.n_states) == ("dtmc", 2)
    assert d.transitions[1, 0] == 0.25


def test_mdp_action_column_and_unsorted_lines(tmp_path):
    write(tmp_path / "a.tra", "2 3 4\n1 0 1 1 stay\n0 1 1 1 go\n0 0 0 0.5 wait\n"
                              "0 0 1 0.5 wait\n")
    m = load_model(tmp_path / "a.tra")
    assert m.action_labels.tolist() == ["wait", "go", "stay"]
    assert m.transitions.toarray().tolist() == [[0.5, 0.5], [0, 1], [0, 1]]


def test_initial_states_from_init_label(tmp_path):
    write(tmp_path / "m.tra", "3 3\n0 0 1\n1 1 1\n2 2 1\n")
    write(tmp_path / "m.lab", '0="init" 1="x"\n1: 0\n2: 0 1\n')
    assert load_model(tmp_path / "m.tra").initial_states.tolist() == [1, 2]


def test_deadlocks_fixed_and_counted(tmp_path):
    write(tmp_path / "d.tra", "4 2\n0 1 1\n1 3 1\n")  # states 2 and 3 have no transitions
    m = load_model(tmp_path / "d.tra")
    assert m.n_fixed_deadlocks == 2
    assert m.transitions[2, 2] == 1 and m.transitions[3, 3] == 1
    with pytest.raises(FormatError, match="deadlock"):
        load_model(tmp_path / "d.tra", fix_deadlocks=False)
    # MDP: state 1 has no choice; its action rewards are padded for the inserted self-loop
    write(tmp_path / "e.tra", "3 2 2\n0 0 1 1\n2 0 0 1\n")
    write(tmp_path / "e.trew", "3 2 2\n0 0 1 5\n2 0 0 7\n")
    e = load_model(tmp_path / "e.tra")
    assert (e.n_fixed_deadlocks, e.n_choices) == (1, 3)
    assert e.rewards["default"].action.tolist() == [5, 0, 7]


# one test per kind of malformed input: (file name, content, line, message fragment)
BAD_PRISM = [
    ("t.tra", "3 3\n0 1 1\n1 2 1\n", 1, "truncated? header says 3 transitions, file has 2"),
    ("t.tra", "3 2\n0 1 1\n1 2 1\n2 2 1\n", 1, "header says 2 transitions, file has 3"),
    ("t.tra", "2 3 1\n0 0 1 1\n1 0 1 1\n", 1, "header says 1 transitions"),
    ("t.tra", "2 5 2\n0 0 1 1\n1 0 1 1\n", 1, "header says 5 choices"),
    ("t.tra", "states 2\n0 1 1\n", 1, "expected a header"),
    ("t.tra", "2 2\n0 1 1\n1 x 1\n", 3, "expected a number, got 'x'"),
    ("t.tra", "2 2\n0 1 1\n1 1 1 1\n", 3, "expected 3 columns"),
    ("t.tra", "2 2\n0 1 1\n1 1\n", 3, "expected 3 columns"),
    ("t.tra", "2 2\n0 1 0.5\n1 1 1\n", 2, "state 0 sum to 0.5, expected 1"),
    ("t.tra", "2 2\n0 5 1\n1 1 1\n", 2, "target state 5 out of range 0..1"),
    ("t.tra", "2 2\n0 1 1\n-1 1 1\n", 3, "source state -1 out of range"),
    ("t.tra", "2 2\n0 1 1\n1.5 1 1\n", 3, "source state must be an integer, got 1.5"),
    ("t.tra", "2 3\n0 1 0.5\n1 1 1\n0 1 0.5\n", 4, "duplicate transition 0 -> 1 (first given "
                                                   "on line 2)"),
    ("t.tra", "2 2\n0 1 1.5\n1 1 1\n", 2, "probability 1.5 out of [0, 1]"),
    ("t.tra", "2 2\n0 1 nan\n1 1 1\n", 2, "expected a number, got 'nan'"),
    ("t.tra", "2 3 2\n0 1 1 1\n1 0 1 1\n", None, "state 0 has no transition for choice 0"),
    ("t.lab", '0="init" 1="goal"\n0: 0\n1: 7\n', 3, "unknown label id 7"),
    ("t.lab", '0="init" 1="goal"\n0: 0\n0: 1\n', 3, "state 0 is listed twice"),
    ("t.lab", 'init goal\n0: 0\n', 1, "expected label declarations"),
    ("t.lab", '0="init"\n0 0\n', 2, "expected 'state: label ids'"),
    ("t.lab", '0="init"\n9: 0\n', 2, "state 9 out of range 0..1"),
    ("t.lab", "#DECLARATION\ninit\n#END\n0 init\n1 goal\n", 5, "unknown label 'goal'"),
    ("t.sta", "(x,b)\n0:(0,false)\n1:(1,true)\n1:(1,true)\n", None, "3 state valuations"),
    ("t.sta", "(x,b)\n0:(0,false)\n0:(1,true)\n", 3, "state 0 is listed twice"),
    ("t.sta", "(x,b)\n0:(0,false)\n1:(1)\n", 3, "expected 3 columns"),
    ("t.sta", "x,b\n0:(0,false)\n1:(1)\n", 1, "expected a variable list"),
    ("t.srew", "2 2\n0 1\n", 1, "header says 2 entries, file has 1"),
    ("t.srew", "2 1\n5 1\n", 2, "state 5 out of range"),
    ("t.srew", "2 2\n0 1\n0 2\n", 3, "state 0 is listed twice"),
    ("t.trew", "2 1\n0 0 1\n", 2, "reward for a transition that is not in the .tra file"),
    ("t.trew", "2 2\n0 1 1\n0 1 2\n", 3, "duplicate transition reward"),
    ("t.trew", "3 1\n0 1 1\n", 1, "does not match the model"),
]


@pytest.mark.parametrize("name, content, line, message", BAD_PRISM,
                         ids=[f"{b[0]}:{b[3][:30]}" for b in BAD_PRISM])
def test_prism_malformed(tmp_path, name, content, line, message):
    if not name.endswith(".tra"):
        write(tmp_path / "t.tra", "2 2\n0 1 1\n1 1 1\n")
    write(tmp_path / name, content)
    with pytest.raises(FormatError) as ei:
        load_model(tmp_path / "t.tra")
    e = ei.value
    assert message in str(e), str(e)
    assert e.path == str(tmp_path / name)
    assert e.line == line
    assert "\n" not in str(e)


def test_non_number_located_in_a_big_file(tmp_path):
    # the bad token sits far beyond the first re-scan chunk
    n = 200_000
    body = "".join(f"{i} {i} 1\n" for i in range(n))
    lines = body.split("\n")
    lines[150_000] = "150000 15o000 1"
    write(tmp_path / "big.tra", f"{n} {n}\n" + "\n".join(lines))
    with pytest.raises(FormatError, match="got '15o000'") as ei:
        load_model(tmp_path / "big.tra")
    assert ei.value.line == 150_002


def test_missing_file_and_unknown_extension(tmp_path):
    with pytest.raises(FormatError, match="no such file"):
        load_model(tmp_path / "none.tra")
    with pytest.raises(UserError, match="unknown model file extension '.txt'"):
        load_model(tmp_path / "m.txt")
    with pytest.raises(UserError, match="only be given for PRISM explicit"):
        load_model(tmp_path / "m.npz", labels="x.lab")


# ----------------------------------------------------------------------------- DRN
DRN_MDP = """// hand-written
@type: MDP
@value_type: double
@parameters

@reward_models
r
@nr_states
3
@nr_choices
4
@model
state 0 [1] init
\taction a [2]
\t\t1 : 1
\taction b [0]
\t\t1 : 0.5
\t\t2 : 0.5
state 1 [0]
\taction c [0]
\t\t1 : 1
state 2 [0] goal
\taction c [0]
\t\t2 : 1
"""




def test_read_drn_hand_written(tmp_path):
    m = read_drn(write(tmp_path / "m.drn", DRN_MDP))
    assert (m.kind, m.n_states, m.n_choices, m.n_transitions) == ("mdp", 3, 4, 5)
    assert m.action_labels.tolist() == ["a", "b", "c", "c"]
    assert m.rewards["r"].state.tolist() == [1, 0, 0]
    assert m.rewards["r"].action.tolist() == [2, 0, 0, 0]
    assert np.flatnonzero(m.labels["goal"]).tolist() == [2]
    assert m.transitions.toarray().tolist() == [[0, 1, 0], [0, 0.5, 0.5], [0, 1, 0],
                                                [0, 0, 1]]


BAD_DRN = [
    ("@type: MDP", "@type: CTMC", 2, "model type 'CTMC' is not supported"),
    ("@value_type: double", "@value_type: parametric", 3, "value type 'parametric'"),
    ("@parameters\n\n", "@parameters\np q\n", 5, "parametric models are not supported"),
    ("@nr_states\n3", "@nr_states\n4", None, "@nr_states says 4, the model has 3 states"),
    ("@nr_choices\n4", "@nr_choices\n5", None, "@nr_choices says 5"),
    ("\t\t1 : 0.5\n\t\t2", "\t\t1 : 0.25\n\t\t2", 16, "sum to 0.75, expected 1"),
    ("\t\t2 : 0.5", "\t\t2 : zz", 18, "expected a number, got 'zz'"),
    ("\t\t2 : 0.5", "\t\t9 : 0.5", 18, "successor state 9 out of range"),
    ("\t\t2 : 0.5", "\t\t1 : 0.5", 18, "duplicate successor 1"),
    ("state 1 [0]", "state 2 [0]", 19, "state 2 where state 1 was expected"),
    ("state 1 [0]", "state 1", 19, "expected 1 state rewards"),
    ("state 1 [0]", "banana", 19, "expected 'state ...'"),
    ("@model\n", "@foo\n@model\n", 12, "unsupported DRN section @foo"),
]


@pytest.mark.parametrize("old, new, line, message", BAD_DRN, ids=[b[3][:30] for b in BAD_DRN])
def test_drn_malformed(tmp_path, old, new, line, message):
    assert old in DRN_MDP
    p = write(tmp_path / "m.drn", DRN_MDP.replace(old, new, 1))
    with pytest.raises(FormatError) as ei:
        read_drn(p)
    assert message in str(ei.value), str(ei.value)
    assert ei.value.line == line
    assert ei.value.path == str(p)


def test_drn_truncated(tmp_path):
    p = write(tmp_path / "m.drn", DRN_MDP[:DRN_MDP.index("state 2")])
    with pytest.raises(FormatError, match=r"says 3, the model has 2 states \(truncated\?\)"):
        read_drn(p)
    p = write(tmp_path / "m.drn", DRN_MDP[:DRN_MDP.index("@model")])
    with pytest.raises(FormatError, match="no @model section"):
        read_drn(p)


# ----------------------------------------------------------------------------- atomic writes
def test_failed_write_leaves_nothing(tmp_path):
    m = Dtmc(sp.identity(2, format="csr"), initial_states=[0],
             labels={'bad"name': np.array([True, False])})
    with pytest.raises(UserError):
        save_model(m, tmp_path / "x.tra")
    with pytest.raises(UserError):
        save_model(m.with_(labels={"has space": np.array([True, False])}), tmp_path / "x.drn")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_is_atomic_and_removes_stale_rewards(tmp_path):
    m = small_mdp()
    save_model(m, tmp_path / "m.tra")
    save_model(m.with_(rewards={}), tmp_path / "m.tra")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.lab", "m.sta", "m.tra"]
    assert load_model(tmp_path / "m.tra").rewards == {}


# ----------------------------------------------------------------------------- stormpy oracle
QV = "qvbs-src/prismmodelchecker+prism/prism-tests/functionality/verify"


def _storm_matrix(sm):
    rows = []
    for r in range(sm.nr_choices):
        for e in sm.transition_matrix.get_row(r):
            rows.append((r, e.column, e.value))
    return sorted(rows)


def _our_matrix(m):
    coo = m.transitions.tocoo()
    return sorted(zip(coo.row.tolist(), coo.col.tolist(), coo.data.tolist()))


@pytest.mark.storm
@pytest.mark.parametrize("model", ["mdp", "dtmc"])
def test_drn_written_by_mcadas_read_by_storm(tmp_path, model):
    stormpy = pytest.importorskip("stormpy")
    m = small_mdp() if model == "mdp" else load_model(example_path("die"))
    write_drn(m, tmp_path / "m.drn")
    sm = stormpy.build_model_from_drn(str(tmp_path / "m.drn"))
    assert (sm.nr_states, sm.nr_choices, sm.nr_transitions) == \
        (m.n_states, m.n_choices, m.n_transitions)
    assert [(r, c) for r, c, _ in _storm_matrix(sm)] == [(r, c) for r, c, _ in _our_matrix(m)]
    assert np.allclose([p for *_, p in _storm_matrix(sm)], [p for *_, p in _our_matrix(m)])
    for name, mask in m.labels.items():
        if mask.any():
            assert sorted(sm.labeling.get_states(name)) == np.flatnonzero(mask).tolist()
    assert set(sm.reward_models) == set(m.rewards)
    for name, rm in m.rewards.items():
        srm = sm.reward_models[name]
        if rm.state is not None:
            assert list(srm.state_rewards) == rm.state.tolist()
        if rm.action is not None:
            assert list(srm.state_action_rewards) == rm.action.tolist()


@pytest.mark.storm
@pytest.mark.parametrize("prism_file", ["mdps/rewards/mdp_rewards.nm",
                                        "dtmcs/rewards/dtmc_rewards.pm",
                                        "dtmcs/dtmc_pctl.pm"])
def test_drn_written_by_storm_read_by_mcadas(tmp_path, shared_dir, prism_file):
    stormpy = pytest.importorskip("stormpy")
    prog = stormpy.parse_prism_program(str(shared_dir / QV / prism_file))
    opts = stormpy.BuilderOptions(build_full=True)
    opts.set_build_state_valuations()
    opts.set_build_choice_labels(True)
    sm = stormpy.build_model(prog, options=opts)
    stormpy.io.export_to_drn(sm, str(tmp_path / "s.drn"))
    m = read_drn(tmp_path / "s.drn")
    assert (m.n_states, m.n_choices, m.n_transitions) == \
        (sm.nr_states, sm.nr_choices, sm.nr_transitions)
    assert [(r, c) for r, c, _ in _our_matrix(m)] == [(r, c) for r, c, _ in _storm_matrix(sm)]
    assert np.allclose([p for *_, p in _our_matrix(m)], [p for *_, p in _storm_matrix(sm)],
                       rtol=0, atol=1e-15)
    for name in sm.labeling.get_labels():
        got = np.flatnonzero(m.labels[name]).tolist() if name in m.labels else []
        assert got == sorted(sm.labeling.get_states(name)), name
    assert set(m.rewards) == set(sm.reward_models)
    for name, srm in sm.reward_models.items():
        rm = m.rewards[name]
        st = rm.state if rm.state is not None else np.zeros(m.n_states)
        ac = rm.action if rm.action is not None else np.zeros(m.n_choices)
        if srm.has_state_rewards:
            assert st.tolist() == list(srm.state_rewards)
        if srm.has_state_action_rewards:
            assert ac.tolist() == list(srm.state_action_rewards)
    # valuations from Storm's //[s=..] comments
    assert m.valuations is not None and m.valuations.names == ("s",)
    sv = sm.state_valuations
    assert m.valuations["s"].tolist() == [
        int(re.search(r"s=(-?\d+)", sv.to_string(i)).group(1)) for i in range(sm.nr_states)]


@pytest.mark.storm
def test_storm_reads_reference_export_like_mcadas(tmp_path, shared_dir):
    """The adas_v5 reference MDP: mcadas .tra reader vs Storm's DRN reader of our export."""
    stormpy = pytest.importorskip("stormpy")
    m = load_model(shared_dir / EXPLICIT / "adas_v5_2_25_15_50" / "out.tra")
    write_drn(m, tmp_path / "a.drn")
    sm = stormpy.build_model_from_drn(str(tmp_path / "a.drn"))
    assert (sm.nr_states, sm.nr_choices, sm.nr_transitions) == (53868, 100972, 126331)
    assert sorted(sm.labeling.get_states("crashed")) == np.flatnonzero(
        m.labels["crashed"]).tolist()
    # and back: Storm's own export of that model reads to the same matrix
    stormpy.io.export_to_drn(sm, str(tmp_path / "b.drn"))
    m2 = read_drn(tmp_path / "b.drn")
    assert abs(m2.transitions - m.transitions).max() < 1e-15
    assert np.array_equal(m2.group_starts, m.group_starts)


@pytest.mark.storm
def test_storm_boolean_valuations(tmp_path):
    """Storm prints a true boolean as an empty token ('[\\t& x=0]'); positions recover it."""
    stormpy = pytest.importorskip("stormpy")
    write(tmp_path / "b.pm", "dtmc\nmodule M\n x : [-2..3] init 0;\n c : bool init false;\n"
          " [] x<3 -> 0.5:(x'=x+1) + 0.5:(c'=true);\n [] x=3 -> true;\nendmodule\n")
    opts = stormpy.BuilderOptions(build_full=True)
    opts.set_build_state_valuations()
    sm = stormpy.build_model(stormpy.parse_prism_program(str(tmp_path / "b.pm")), options=opts)
    stormpy.io.export_to_drn(sm, str(tmp_path / "b.drn"))
    m = read_drn(tmp_path / "b.drn")
    # by hand: (c, x) pairs reachable from (false, 0); c true means Storm printed ""
    pairs = {(bool(c), int(x)) for c, x in zip(m.valuations["c"], m.valuations["x"])}
    assert pairs == {(False, 0), (False, 1), (False, 2), (False, 3),
                     (True, 0), (True, 1), (True, 2), (True, 3)}
    assert m.valuations.row(int(m.initial_states[0])) == {"c": False, "x": 0}
