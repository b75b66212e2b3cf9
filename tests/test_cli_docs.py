"""The ``leap-eval``, ``leap-bench`` and ``leap-terrains`` command lines in README.md and docs/ parse
(parsing only: nothing is checked against this machine, nothing runs)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PROGS = ("leap-eval", "leap-bench", "leap-terrains")
_INLINE = re.compile(r"`((?:" + "|".join(PROGS) + r")\b[^`]*)`")


def _placeholder(token: str) -> bool:
    """A token that stands for a value (B, WxH, PATH, …, [--flag X], {a,b}), or --help."""
    return token.isupper() or any(c in token for c in "[]<>{}…") or token in ("...", "WxH", "--help")


def _commands() -> list[tuple[str, str]]:
    """(where, command line) of every documented invocation, continuation lines joined."""
    found = []
    for doc in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        lines = doc.read_text(encoding="utf-8").splitlines()
        in_code = False
        for n, line in enumerate(lines, 1):
            k = n
            while line.endswith("\\") and k < len(lines):  # a continued command line
                line, k = line[:-1] + " " + lines[k].strip(), k + 1
            if line.lstrip().startswith("```"):
                in_code = not in_code
                continue
            candidates = [line.strip()] if in_code else _INLINE.findall(line)
            for cmd in candidates:
                cmd = cmd.split(" #")[0].split(";")[0].rstrip(" &")
                if cmd.split(" ")[0] in PROGS:
                    found.append((f"{doc.name}:{n}", cmd))
    return found


COMMANDS = [
    (w, c) for w, c in _commands() if " " in c and not any(_placeholder(t) for t in shlex.split(c)[1:])
]


def test_the_docs_have_commands_of_every_cli():
    assert {c.split()[0] for _, c in COMMANDS} == set(PROGS)


@pytest.mark.parametrize(("where", "cmd"), COMMANDS, ids=[w for w, _ in COMMANDS])
def test_documented_command_parses(where, cmd):
    from leap.bench.cli import parse_args as bench
    from leap.learn.evaluate.cli import parse_args as evaluate
    from leap.terrain.cli import parse_args as terrains

    prog, *argv = shlex.split(cmd)
    parse = {"leap-eval": evaluate, "leap-bench": bench, "leap-terrains": terrains}[prog]
    try:
        parse(argv)
    except SystemExit as e:
        pytest.fail(f"{where}: {cmd!r} does not parse (exit {e.code})")
