"""Every command line the README shows works as typed: the shell reads it as one
command (no redirection by an unquoted < or >) and the command's own parser takes it."""

import re
import shlex
from pathlib import Path

import pytest

from bodyshape_app.cli.commands import build_parser as runtime_parser
from model_builder.cli import build_parser as builder_parser

README = Path(__file__).resolve().parents[1] / "README.md"


def _commands() -> list[str]:
    """The ``bodyshape`` and ``bodyshape-build`` lines of the README's bash blocks
    (continuations joined, comments dropped, ``[optional]`` parts left out)."""
    text = README.read_text(encoding="utf-8")
    out = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        joined = re.sub(r"\\\n\s*", " ", block)
        for line in joined.splitlines():
            line = line.strip()
            if re.match(r"(bodyshape|bodyshape-build)( |$)", line):
                out.append(line)
    return out


COMMANDS = _commands()


def test_the_readme_shows_commands():
    assert len(COMMANDS) > 20


@pytest.mark.parametrize("line", COMMANDS)
def test_a_readme_command_is_one_command_its_parser_takes(line):
    lexer = shlex.shlex(line, posix=True, punctuation_chars=True)
    lexer.whitespace_split = True
    words = list(lexer)
    # Anything the shell takes for an operator (<, >, |, ;, &) outside quotes.
    cut = next((i for i, w in enumerate(words) if w == "#" or w.startswith("#")), len(words))
    words = words[:cut]
    assert not [w for w in words if set(w) <= set("<>|;&")], line
    words = [w for w in words if not (w.startswith("[") or w.endswith("]"))]
    parser = builder_parser() if words[0] == "bodyshape-build" else runtime_parser()
    try:
        parser.parse_args(words[1:])
    except SystemExit as exc:
        pytest.fail(f"{line}: the parser refuses it (exit {exc.code})")
