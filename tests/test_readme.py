"""The README's "Use" section runs as written, in order, in an empty directory: every
``mcadas`` line of its bash block exits 0 and the Python snippet runs (and prints no
per-state arrays)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path


README = Path(__file__).resolve().parents[1] / "README.md"
FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.M | re.S)


def use_section():
    text = README.read_text(encoding="utf-8")
    start = text.index("## Use")
    end = text.find("\n## ", start + 1)
    return text[start:end if end > 0 else len(text)]


def commands_and_snippets():
    """``mcadas`` command lines and ``("write", name, text)`` for each ``cat > NAME <<'EOF'``
    here-document of the bash blocks, in order; the python blocks."""
    cmds, snippets = [], []
    for m in FENCE.finditer(use_section()):
        lang, code = m.group(1).strip(), m.group(2)
        if lang == "bash":
            lines = code.splitlines()
            i = 0
            while i < len(lines):
                here = re.fullmatch(r"cat > (\S+) <<'EOF'", lines[i].strip())
                if here:
                    end = lines.index("EOF", i + 1)
                    cmds.append(("write", here.group(1), "\n".join(lines[i + 1:end]) + "\n"))
                    i = end + 1
                    continue
                words = shlex.split(lines[i], comments=True)   # '# ...' is a comment
                if words:
                    cmds.append(shlex.join(words))
                i += 1
        elif lang == "python":
            snippets.append(code)
    return cmds, snippets


def test_use_section_has_commands_and_a_snippet():
    cmds, snippets = commands_and_snippets()
    assert len(cmds) >= 6
    assert all(isinstance(c, tuple) or c.startswith("mcadas ") for c in cmds), cmds
    assert len(snippets) == 1


def test_readme_commands_run_as_written(tmp_path, sim_cache, monkeypatch, capsys):
    from mcadas.cli import main

    monkeypatch.setenv("MCADAS_CACHE_DIR", str(sim_cache))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    cmds, snippets = commands_and_snippets()
    made = set()
    for cmd in cmds:
        if isinstance(cmd, tuple):          # a here-document: the README makes this file
            (work / cmd[1]).write_bytes(cmd[2].encode())
            made.add(cmd[1])
            continue
        argv = shlex.split(cmd)[1:]
        # every file a command reads was made by an earlier command of the README
        for a in argv:
            if re.fullmatch(r"[\w.-]+\.(tra|npz|drn|csv|json|png|prism|props)", a) \
                    and a not in made:
                assert "-o" in argv or "--policy" in argv or "--scheduler" in argv, \
                    f"{cmd!r} reads {a}, which no earlier README command makes"
        rc = main(argv)
        out, err = capsys.readouterr()
        assert rc == 0, f"{cmd!r} exited {rc}: {err.strip()}"
        made |= {p.name for p in work.iterdir()}
    assert {"human.tra", "adas.npz", "sched.json", "policy.csv", "results.csv"} <= made
    if any("pareto.png" in c for c in cmds if isinstance(c, str)):
        assert "pareto.png" in made
    ns: dict = {}
    exec(compile(snippets[0], "README.md", "exec"), ns)
    out = capsys.readouterr().out
    assert "[" not in out.splitlines()[0], "the snippet prints arrays"
    assert len(out) < 400
    value, lower, upper, accuracy = out.splitlines()[0].split()
    assert float(lower) <= float(value) <= float(upper) and accuracy in ("exact", "bounded")
