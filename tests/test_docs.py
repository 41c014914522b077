"""Run the code blocks of every ``docs/*.md`` page.

Conventions (new pages are picked up automatically):

* ```` ```python ```` blocks of one page run in order in one shared namespace, in a fresh
  temporary working directory per page.
* ```` ```console ```` blocks: each line starting with ``$ mcadas`` runs through
  ``mcadas.cli.main(shlex.split(...))`` in the same working directory and must exit 0.
  Other lines are expected output and are not compared.
* Fence info words change that: ```` ```console expect-fail ```` (every command must exit
  with status 2, a user error), ```` ```python no-run ```` / ```` ```console no-run ```` (shown,
  not executed).  Blocks in other languages (``text``, ``bash`` ...) are not executed.
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)


def blocks(page: Path):
    """(language, options, code, line) for each fenced block of a page."""
    text = page.read_text()
    for m in FENCE.finditer(text):
        info = m.group(1).split()
        lang, opts = (info[0], set(info[1:])) if info else ("", set())
        yield lang, opts, m.group(2), text[:m.start()].count("\n") + 1


PAGES = sorted(DOCS.glob("*.md"))


def test_docs_exist():
    assert PAGES, f"no pages in {DOCS}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_page(page, tmp_path, capsys, monkeypatch):
    from mcadas.cli import main

    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": f"docs_{page.stem}"}
    ran = 0
    for lang, opts, code, line in blocks(page):
        if "no-run" in opts:
            continue
        where = f"{page.name}:{line}"
        if lang == "python":
            try:
                exec(compile(code, where, "exec"), ns)
            except Exception as e:  # pragma: no cover - shown on failure
                pytest.fail(f"{where}: python block raised {type(e).__name__}: {e}")
            ran += 1
        elif lang == "console":
            for cmd in code.splitlines():
                if not cmd.startswith("$ "):
                    continue
                argv = shlex.split(cmd[2:])
                if argv[0] != "mcadas":
                    pytest.fail(f"{where}: console commands must start with 'mcadas': {cmd}")
                rc = main(argv[1:])
                out, err = capsys.readouterr()
                want = 2 if "expect-fail" in opts else 0
                assert rc == want, f"{where}: {cmd!r} exited {rc}, expected {want}\n{out}{err}"
                ran += 1
    assert os.getcwd() == str(tmp_path)
    if not ran:
        pytest.skip(f"{page.name} has no executable blocks")
