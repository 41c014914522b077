"""One vocabulary of named ADAS properties (mcadas.adas.properties): names -> PCTL from the
scenario's road length, PCTL -> names for figures and summaries, and new names by one
register() call."""

import pytest

import mcadas
from mcadas.adas import Scenario, build_human_dtmc
from mcadas.adas import properties as P
from mcadas.adas.properties import classify, expand, match, property_text, register
from mcadas.adas.sweep import resolve_properties, run_sweep
from mcadas.errors import UnsupportedError, UserError
from mcadas.pctl import parse_property

from adas_util import constant_tables

#: (name, system, length, T) -> text, written out by hand from SPEC.md 7.1
CASES = [
    ("safety", "human", 500, None, "P=? [F crash]"),
    ("safety", "adas", 400, None, "Pmin=? [F crash]"),
    ("liveness", "human", 400, 19, "P=? [F x=400 & t<19]"),
    ("liveness", "adas", 500, 21, "Pmax=? [F x=500 & t<21]"),
    ("end", "human", 450, None, "P=? [F x=450]"),
    ("conditional-liveness", "human", 400, 16, "P=? [F (x=400 & t<16) || F x=400]"),
    ("paper-liveness", "adas", 400, 22, "Pmax=? [!crash U (x=400 & t<=22)]"),
    ("completeness", "human", 400, None, "P=? [F crash | x=400 | t=30]"),
]


@pytest.mark.parametrize("name,system,L,T,text", CASES)
def test_names_to_pctl_and_back(name, system, L, T, text):
    spec = name if T is None else f"{name}:{T}"
    assert property_text(spec, system=system, length=L) == text
    m = match(text)
    assert (m.name, m.T) == (name, T)
    assert m.length == (None if name == "safety" else L)     # safety does not name L
    # spacing, brackets and min/max do not matter
    loose = text.replace("P=?", "Pmax=?").replace(" ", "  ").replace("[", "[ ")
    assert classify(loose) == (name, T)


def test_reference_spellings_are_recognised():
    assert classify("Pmin=? [ F crashed ]") == ("safety", None)
    assert classify("P=? [ F crashed | (x=500) | (t=30)]") == ("completeness", None)
    assert classify("P=? [ F (x=500 & t < 16) || F x=500 ]") == ("conditional-liveness", 16)


@pytest.mark.parametrize("text", ["P=? [F x=500 & t<=21]", "P=? [F x=500 & t<21 & x=400]",
                                  "R=? [F crash]", "P=? [G !crash]", "not pctl ]["])
def test_other_properties_are_not_named(text):
    assert classify(text) is None


def test_classify_can_require_the_length():
    assert classify("P=? [F x=400 & t<21]", length=400) == ("liveness", 21)
    assert classify("P=? [F x=400 & t<21]", length=500) is None


def test_expand_lists_ranges_and_default():
    assert expand("liveness:20,22", system="adas", length=400) == [
        "Pmax=? [F x=400 & t<20]", "Pmax=? [F x=400 & t<22]"]
    human = expand("default", system="human", length=400)
    assert human[0] == "P=? [F crash]" and human[-1] == "P=? [F x=400]" and len(human) == 13
    assert [classify(t) for t in human[1:-1]] == [("liveness", t) for t in range(16, 27)]
    # defined on the MDP too (the true conditional optimum); liveness-safest is lexicographic
    assert expand("conditional-liveness:16", system="adas", length=400) == [
        "Pmax=? [F (x=400 & t<16) || F x=400]"]
    assert expand("liveness-safest", system="adas") == [
        "multilex(Pmin=? [F crash], Pmax=? [F x=500 & t<21])"]
    assert expand("liveness-safest", system="human") == ["P=? [F x=500 & t<21]"]
    with pytest.raises(UnsupportedError, match="not defined for the ADAS MDP"):
        P.VOCABULARY["completeness"].__class__("x", human="P=? [F x={L}]", adas=None).text(
            "adas")
    with pytest.raises(UserError, match="unknown named property 'speed'"):
        expand("safety,speed:3", system="adas")
    with pytest.raises(UserError, match="takes no ':T'"):
        property_text("safety:3", system="adas")


@pytest.fixture
def scratch_vocabulary():
    saved = dict(P.VOCABULARY)
    yield
    P.VOCABULARY.clear()
    P.VOCABULARY.update(saved)
    P._CACHE.clear()
    P.NAMED_PROPERTIES = tuple(saved)


def test_a_new_name_is_one_register_call(scratch_vocabulary):
    register("liveness-strict:T", human="P=? [F x={L} & t<={T}]",
             adas="Pmax=? [F x={L} & t<={T}]", doc="reach the end by T s inclusive")
    assert "liveness-strict" in P.NAMED_PROPERTIES
    assert property_text("liveness-strict:21", system="adas", length=400) == \
        "Pmax=? [F x=400 & t<=21]"
    assert classify("P=? [F x = 500 & t <= 18]") == ("liveness-strict", 18)
    assert resolve_properties("safety,liveness-strict:20:21", systems=["human"]) == {
        "human": ["P=? [F crash]", "P=? [F x = 500 & t <= 20]", "P=? [F x = 500 & t <= 21]"]}
    # callables work as templates too (for properties that are not one format string)
    register("late", human=lambda L, H, T: f"P=? [F x={L} & t>={H}]", adas=None)
    assert property_text("late", system="human", length=300) == "P=? [F x=300 & t>=30]"
    assert classify("P=? [F x=300 & t>=30]") == ("late", None)


def test_sweep_uses_the_scenarios_road_length():
    """length=400: the named properties say x=400 and the values are those of the
    400 m model, checked directly."""
    t = constant_tables(gains=3, crash=0.2, dx=150, vf=30, dt=6, acc=0, p1=0.5, p2=0.5)
    rows = run_sweep([(2, 30, 20, 40)], systems="human",
                     properties="safety,liveness:12,end,paper-liveness:12", tables=t,
                     workers=1, progress="none", length=400)
    assert [r["property"] for r in rows] == [
        "P=? [F crash]", "P=? [F x = 400 & t < 12]", "P=? [F x = 400]",
        str(parse_property("P=? [!crash U (x=400 & t<=12)]"))]
    model = build_human_dtmc(Scenario(2, 30, 20, 40, length=400), t)
    for r in rows:
        assert not r["error"], r["error"]
        assert r["value"] == pytest.approx(mcadas.check(model, r["property"]).value, abs=1e-12)
    assert [classify(r["property"]) for r in rows] == [
        ("safety", None), ("liveness", 12), ("end", None), ("paper-liveness", 12)]


def test_figures_read_rows_of_any_road_length():
    from mcadas.adas.figures import box_data

    rows = []
    for s, crash, live in (("human", 0.5, 0.3), ("adas", 0.2, 0.6)):
        op = "P" if s == "human" else "Pmax"
        rows += [dict(driver=2, v0=30, v1=20, x1=40, system=s, error="", value=crash,
                      property=("P" if s == "human" else "Pmin") + "=? [F crash]")]
        rows += [dict(driver=2, v0=30, v1=20, x1=40, system=s, error="", value=live,
                      property=f"{op}=? [F x = 400 & t < {T}]") for T in range(16, 27)]
    rows.append(dict(driver=2, v0=30, v1=20, x1=40, system="human", error="", value=0.5,
                     property="P=? [F x = 400]"))
    bd = box_data(rows, T=18)      # liveness > 0 from T = 16 on: m(v0) = 16, kept for 16..19
    assert bd["safety"] == {("human", 2): [0.5], ("adas", 2): [0.2]}
    # human: 0.3 / 0.5; ADAS: min(0.6 / (1 - 0.2), 1)
    assert bd["liveness"][("human", 2)] == [pytest.approx(0.6)]
    assert bd["liveness"][("adas", 2)] == [pytest.approx(0.75)]


def test_cli_sweep_length(tmp_path, capsys):
    from mcadas.adas.sweep import read_results
    from mcadas.adas.tablegen import save_tables
    from mcadas.cli import main

    tdir = save_tables(constant_tables(gains=3, crash=0.2, dx=150, vf=30, dt=6, acc=0,
                                       p1=0.5, p2=0.5), tmp_path / "t")
    assert main(["adas", "sweep", "--driver", "2", "--v0", "30", "--v1", "20", "--x1", "40",
                 "--system", "adas", "--properties", "liveness:12,end", "--length", "400",
                 "--tables", str(tdir), "--workers", "1", "-o", str(tmp_path / "r.csv")]) == 0
    rows = read_results(tmp_path / "r.csv")
    assert [r["property"] for r in rows] == ["Pmax=? [F x = 400 & t < 12]", "Pmax=? [F x = 400]"]
    assert all(not r["error"] for r in rows)
