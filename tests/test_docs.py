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
* ```` ```python test-file NAME.py ```` blocks are test files: each is written to a temporary
  directory as ``NAME.py`` and run by pytest in a subprocess (with mcadas's pytest plugin),
  which must pass; with ``expect-fail`` it must fail, and every line of the ``text`` block
  that follows it must appear in pytest's output as shown.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from importlib import metadata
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
        if "no-run" in opts or "test-file" in opts:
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


def _test_files():
    """(page, file name, code, expect_fail, shown E lines, line) of every test-file block."""
    out = []
    for page in PAGES:
        bl = list(blocks(page))
        for i, (lang, opts, code, line) in enumerate(bl):
            if lang != "python" or "test-file" not in opts:
                continue
            names = [o for o in opts if o.endswith(".py")]
            assert len(names) == 1, f"{page.name}:{line}: test-file needs one NAME.py"
            shown = []
            if "expect-fail" in opts and i + 1 < len(bl) and bl[i + 1][0] == "text":
                shown = [ln.rstrip() for ln in bl[i + 1][2].splitlines() if ln.strip()]
            out.append(pytest.param(page, names[0], code, "expect-fail" in opts, shown, line,
                                    id=f"{page.name}:{names[0]}"))
    return out


def _plugin_args(env: dict) -> list[str]:
    """Use the installed pytest11 entry point when there is one; else load the plugin by
    module name with autoloading off (an editable install from before the entry point)."""
    if any(ep.name == "mcadas" for ep in metadata.entry_points(group="pytest11")):
        return []
    env["PYTEST_DISABLE_PLUGIN_AUTOLOAD"] = "1"
    return ["-p", "mcadas.testing.plugin"]


@pytest.mark.parametrize("page,name,code,expect_fail,shown,line", _test_files())
def test_example_test_file(page, name, code, expect_fail, shown, line, tmp_path):
    (tmp_path / name).write_text(code)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    env.pop("PYTEST_ADDOPTS", None)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rf",
           *_plugin_args(env), name]
    run = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    out = run.stdout + run.stderr
    want = 1 if expect_fail else 0
    assert run.returncode == want, f"{page.name}:{line}: pytest exited {run.returncode}, " \
                                   f"expected {want}\n{out}"
    lines = [ln.rstrip() for ln in out.splitlines()]
    missing = [ln for ln in shown if ln not in lines]
    assert not missing, f"{page.name}:{line}: lines shown on the page but not printed: " \
                        f"{missing}\n{out}"
    if expect_fail:
        assert shown, f"{page.name}:{line}: an expect-fail test file needs its output shown"
