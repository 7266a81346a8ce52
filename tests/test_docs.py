"""The README and the docs say what the code does: every ``codrone …`` command they show
parses with the real command line (no flight is run), every file and module they name
exists, the README fits on a screen or two and every doc opens with its summary."""

from __future__ import annotations

import ast
import re
import shlex
from pathlib import Path

import pytest

from codrone.cli import _selected_command, build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md"))
PACKAGES = ("navcore", "runtime_kit", "camera_wire", "companion", "edge", "cloud_tools",
            "sitl_bridge", "codrone")  # fmt: skip
FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.M | re.S)
SPAN = re.compile(r"(?<!`)`([^`\n]+)`(?!`)")
ENV = re.compile(r"^[A-Z_][A-Z0-9_]*=\S*$")


def _argv(line: str) -> list[str] | None:
    """The arguments after ``codrone`` when ``line`` runs it (``VAR=x`` and a
    ``.venv/bin/`` prefix allowed), else None."""
    try:
        words = shlex.split(line, comments=True)
    except ValueError:
        return None
    while words and ENV.match(words[0]):
        words.pop(0)
    if not words or Path(words[0]).name != "codrone" or words[0].startswith("codrone/"):
        return None
    words = words[1:]
    if words and words[-1] == "&":  # backgrounded in a shell example
        words.pop()
    return words or None  # a bare `codrone` names the program, it runs nothing


def codrone_commands(text: str, spans: bool = True) -> list[list[str]]:
    """Every ``codrone`` command in the fenced blocks (and, with ``spans``, the inline
    code) of ``text``."""
    lines = []
    for block in FENCE.findall(text):
        lines += block.replace("\\\n", " ").splitlines()
    if spans:
        lines += SPAN.findall(FENCE.sub("", text))
    return [argv for argv in map(_argv, lines) if argv is not None]


# The docs' placeholders, each filled with one of the values the doc lists for it.
PLACEHOLDERS = {"MIX": "mixed", "$MIX": "mixed", "$w": "mixed", "N": "2"}
SYNOPSIS = ("[", "|", "...", "…")  # a usage summary, not a command to run


def runnable(argv: list[str]) -> list[str] | None:
    """``argv`` with its placeholders filled, or None for a usage summary."""
    if any(mark in word for word in argv for mark in SYNOPSIS):
        return None
    return [PLACEHOLDERS.get(word, word) for word in argv]


def parse_error(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str | None:
    """What argparse says is wrong with ``codrone ARGV``, or None; nothing is run."""
    try:
        build_parser(_selected_command(argv)).parse_args(argv)
    except SystemExit as exc:
        if exc.code not in (0, None):  # 0: --help or --version
            return capsys.readouterr().err.strip().splitlines()[-1]
    return None


@pytest.mark.parametrize(("doc", "at_least"), [("README.md", 5), ("docs/results.md", 12)])
def test_every_codrone_command_in_the_readme_and_the_results_parses(doc, at_least, capsys):
    commands = codrone_commands((ROOT / doc).read_text())
    assert len(commands) >= at_least, commands  # the extraction found them
    errors = {shlex.join(c): e for c in commands if (e := parse_error(c, capsys))}
    assert not errors, errors


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_codrone_command_block_of_the_docs_parses(doc, capsys):
    # The other docs quote commands inline in prose (``codrone bench``, one flag), so
    # only their fenced blocks are commands; placeholders are filled, usage skipped.
    commands = [c for c in map(runnable, codrone_commands(doc.read_text(), False)) if c]
    errors = {shlex.join(c): e for c in commands if (e := parse_error(c, capsys))}
    assert not errors, errors


def test_a_made_up_flag_or_value_does_not_parse(capsys):
    assert parse_error(["eval", "flights", "--policy", "navnet", "--speed", "2"], capsys) is None
    assert "--no-such-flag" in parse_error(["eval", "flights", "--no-such-flag"], capsys)
    assert parse_error(["eval", "flights", "--difficulty", "MIX"], capsys) is not None
    assert parse_error(["bench", "sim", "--seconds", "thirty"], capsys) is not None
    assert parse_error(["no-such-command"], capsys) is not None


def test_placeholders_are_filled_and_usage_summaries_skipped():
    assert runnable(["eval", "flights", "--difficulty", "MIX"]) == [
        "eval", "flights", "--difficulty", "mixed"]  # fmt: skip
    assert runnable(["sitl", "[--seed", "N]"]) is None
    assert runnable(["eval", "flights", "--difficulty", "mix"]) == [
        "eval", "flights", "--difficulty", "mix"]  # fmt: skip


def test_commands_are_found_in_blocks_spans_and_continued_lines():
    text = ("```sh\n.venv/bin/codrone demo --seed 3 \\\n    --duration 120   # why\n"
            "X_THREADS=1 codrone bench sim &\nmake demo\n```\n"
            "Run `codrone eval paper --quick`, not `codrone/cli.py`.\n")  # fmt: skip
    assert codrone_commands(text) == [
        ["demo", "--seed", "3", "--duration", "120"], ["bench", "sim"], ["eval", "paper", "--quick"]
    ]  # fmt: skip


def _top_level_names(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, ast.Import | ast.ImportFrom):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def dotted_name_exists(name: str, root: Path = ROOT) -> bool:
    """``a.b.c`` names a module of the tree at ``root``, or a top-level name in one."""
    parts = name.split(".")
    here = root / parts[0]
    for i, part in enumerate(parts[1:], start=1):
        if (here / part).is_dir() and (here / part / "__init__.py").is_file():
            here = here / part
        elif (here / f"{part}.py").is_file():
            module = here / f"{part}.py"
            return len(parts) == i + 1 or parts[i + 1] in _top_level_names(module)
        else:
            init = here / "__init__.py"
            return init.is_file() and part in _top_level_names(init)
    return True


_TOPS = "|".join(PACKAGES)
_PATH = re.compile(rf"^(?:{_TOPS}|tests|tools|config|docs|systemd)/[\w./*{{}},-]*$")
_BRACES = re.compile(r"\{([^{}]*)\}")
_DOTTED = re.compile(rf"(?<![\w/.-])((?:{_TOPS})(?:\.[A-Za-z_]\w*)+)(?![\w/-])")
_PLACEHOLDER = re.compile(r"(?<![A-Za-z])(?:FILE|MIX|NAME|OUT|DIR|SEED|COLOUR|N)(?![a-z])")
_FILE_SUFFIXES = (".py", ".md", ".json", ".jsonl", ".toml", ".log", ".service", ".png", ".d")


def _expand_braces(word: str) -> list[str]:
    """``a_{b,c}.json`` -> ``a_b.json``, ``a_c.json``, as the shell expands it."""
    match = _BRACES.search(word)
    if match is None:
        return [word]
    head, tail = word[: match.start()], word[match.end() :]
    return [w for alt in match.group(1).split(",") for w in _expand_braces(head + alt + tail)]


def _path_exists(word: str, root: Path) -> bool:
    """A path exists; one with a ``*`` exists when it matches at least one file."""
    word = word.rstrip("/")
    return any(root.glob(word)) if "*" in word else (root / word).exists()


def broken_references(text: str, root: Path = ROOT) -> list[str]:
    """The repository paths and dotted module names in ``text``'s code that do not
    exist (a path with a placeholder, ``FILE`` or ``MIX``, is not checked; a ``{a,b}``
    path is checked for each, a ``*`` one for a match)."""
    broken = []
    fenced = [line for block in FENCE.findall(text) for line in block.splitlines()]
    for span in SPAN.findall(FENCE.sub("", text)) + fenced:
        for word in span.split():
            word = word.strip("(),;:")
            placeholder = _PLACEHOLDER.search(word)
            if _PATH.match(word) and not placeholder:
                broken += [w for w in _expand_braces(word) if not _path_exists(w, root)]
        for name in _DOTTED.findall(span):
            if not name.endswith(_FILE_SUFFIXES) and not dotted_name_exists(name, root):
                broken.append(name)
    return broken


@pytest.mark.parametrize("doc", [ROOT / "README.md", *DOCS], ids=lambda p: p.name)
def test_every_file_and_module_a_doc_names_exists(doc):
    assert broken_references(doc.read_text()) == []


def test_a_moved_module_or_file_is_a_broken_reference():
    text = ("`codrone/sim/flight.py`, `codrone.sim.flight.fly`, `codrone/sim_flight.py`, "
            "`codrone.sim_flight.fly`, `codrone.sim.flight.no_such_name`, `docs/data/FILE.json`, "
            "`docs/{edge,no_such_doc}.md`, `docs/no_such_*.md`, `docs/edge*.md`"
            "\n```sh\npython -m codrone.scheduler.plots table\npython -m codrone.traces\n```\n")
    assert broken_references(text) == [
        "codrone/sim_flight.py", "codrone.sim_flight.fly", "codrone.sim.flight.no_such_name",
        "docs/no_such_doc.md", "docs/no_such_*.md", "codrone.traces",
    ]  # fmt: skip


def test_the_readme_fits_and_starts_with_the_demo():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 160
    assert any("make demo" in line for line in lines[:15])
    pictures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", "\n".join(lines))
    assert pictures and all((ROOT / p).is_file() for p in pictures)


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_doc_opens_with_a_short_summary(doc):
    lines = doc.read_text().splitlines()
    assert lines[0].startswith("# ") and lines[1] == "", "a title, then the summary"
    summary = []
    for line in lines[2:]:
        if not line.startswith(">"):
            break
        summary.append(line)
    assert 1 <= len(summary) <= 10, f"{doc.name}: a summary of 1-10 '>' lines after the title"
