"""The property parser runs on Lark's standalone parser generated from grammar.lark ahead of
time (no table construction at start-up); it must be regenerated after every grammar edit."""

import importlib
import sys

from mcadas.pctl import _generate, _lark_parser, parser


def test_generated_parser_matches_grammar():
    assert _lark_parser.GRAMMAR_SHA256 == _generate.grammar_digest(), (
        "src/mcadas/pctl/_lark_parser.py is stale: grammar.lark changed since it was "
        "generated; run `python -m mcadas.pctl._generate` (or `python "
        "src/mcadas/pctl/_generate.py`) and commit the result")


def test_importing_the_parser_builds_no_lark_tables():
    # the generated module is self-contained: the lark package is not needed to parse
    for name in [m for m in sys.modules if m == "lark" or m.startswith("lark.")]:
        del sys.modules[name]
    sys.modules["lark"] = None            # any `import lark` now fails
    try:
        importlib.reload(_lark_parser)
        importlib.reload(parser)
        node = parser.parse_property('Pmin=? [F "crash"]')
        assert str(node) == 'Pmin=? [F "crash"]'
    finally:
        del sys.modules["lark"]
        importlib.reload(_lark_parser)
        importlib.reload(parser)

