"""The README and the guides in docs/ run as shown.

- Every fenced ```python block runs, each in a fresh namespace, in a scratch folder that holds a link
  to ``tensejax/`` (so that ``tensejax/structures/examples/...`` paths resolve). A block preceded by the line
  ``<!-- no-test -->`` (a long computation) is not run but checked statically: it parses, imports, reads
  attributes that exist and calls with arguments its callables' signatures accept; blocks that are not
  meant to run are fenced as ```text. A block
  preceded by ``<!-- run by tests/FILE.py -->`` is run by that file instead (it finds the block by the
  marker and checks what the block computes; here: that the file does so).
- Every ``tensejax ...`` command line in a ```bash block parses with the real parser (nothing is run),
  and every ``python script.py`` it names exists.
- Every ```json block is valid JSON; one that describes a structure passes its validation.
- Every relative link (and its #anchor, for Markdown targets) points to something that exists.
"""

from __future__ import annotations

import ast
import contextlib
import inspect
import io
import json
import os
import re
import shlex
import textwrap
import unicodedata
from pathlib import Path
from typing import NamedTuple

import pytest

from tensejax.cli import build_parser
from tensejax.cli.common import InvalidInput

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

# Pages whose ```python blocks are not run, with the reason (their commands, JSON and links are still
# checked); TENSEJAX_DOCS_ALL=1 runs them too. Empty: every page runs, after the other tests (conftest.py),
# whose compiled programs the examples reuse.
NOT_RUN: dict[str, str] = {}
RUN_ALL = os.environ.get("TENSEJAX_DOCS_ALL", "") not in ("", "0")

SHELLS = {"bash", "sh", "shell", "console"}
NO_TEST = "<!-- no-test -->"
RUN_BY = re.compile(r"<!-- run by (tests/[\w/]+\.py) -->")


class Block(NamedTuple):
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    skip: bool
    run_by: str | None  # the test file that runs it (RUN_BY)


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a Markdown page (fences may be indented, e.g. inside a list)."""
    found, lines = [], page.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^(\s*)(`{3,})\s*([\w+-]*)", lines[i])
        if not m:
            i += 1
            continue
        indent, fence, lang = m.groups()
        prev = next((lines[k].strip() for k in range(i - 1, -1, -1) if lines[k].strip()), "")
        end = i + 1
        while end < len(lines) and not lines[end].strip().startswith(fence):
            end += 1
        body = "\n".join(line[len(indent) :] if line.startswith(indent) else line for line in lines[i + 1 : end])
        run_by = marked.group(1) if (marked := RUN_BY.fullmatch(prev)) else None
        found.append(Block(page, i + 1, lang.lower(), textwrap.dedent(body), prev == NO_TEST, run_by))
        i = end + 1
    return found


def _id(b: Block) -> str:
    return f"{b.page.relative_to(ROOT)}:{b.line}"


ALL = [b for page in PAGES for b in blocks(page)]
PYTHON = [b for b in ALL if b.lang == "python" and b.run_by is None and not b.skip]
NOT_RUN_PYTHON = [b for b in ALL if b.lang == "python" and b.skip]  # too long to run: checked statically
SHELL = [b for b in ALL if b.lang in SHELLS]


# --- Python blocks --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("docs")
    (folder / "tensejax").symlink_to(ROOT / "tensejax", target_is_directory=True)
    return folder


@pytest.mark.parametrize("block", PYTHON, ids=_id)
def test_python_block_runs(block: Block, scratch, monkeypatch):
    page = str(block.page.relative_to(ROOT))
    if page in NOT_RUN and not RUN_ALL:
        pytest.skip(f"{page} is in NOT_RUN: {NOT_RUN[page]}")
    monkeypatch.chdir(scratch)
    code = compile(block.code, _id(block), "exec")
    with contextlib.redirect_stdout(io.StringIO()):
        exec(code, {"__name__": "__main__"})  # a fresh namespace per block


@pytest.mark.parametrize("block", NOT_RUN_PYTHON, ids=_id)
def test_python_block_not_run_uses_the_api_as_it_is(block: Block):
    """A block marked ``<!-- no-test -->`` (a long computation) is not run, but it parses, its imports
    import, every attribute it reads from an imported name exists, and every call of an imported callable
    binds to its signature (the number of positional arguments, the keyword names)."""
    tree = ast.parse(block.code, _id(block))
    names: dict = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            exec(compile(ast.Module([node], []), _id(block), "exec"), names)  # noqa: S102

    def resolve(node):  # the object an expression of imported names and attributes stands for, or None
        if isinstance(node, ast.Name):
            return names.get(node.id)
        if isinstance(node, ast.Attribute) and (base := resolve(node.value)) is not None:
            assert hasattr(base, node.attr), f"{_id(block)}: {ast.unparse(node)} does not exist"
            return getattr(base, node.attr)
        return None

    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            resolve(node)
        if isinstance(node, ast.Call) and callable(f := resolve(node.func)):
            if any(isinstance(a, ast.Starred) for a in node.args) or any(k.arg is None for k in node.keywords):
                continue
            try:
                signature = inspect.signature(f)
            except (TypeError, ValueError):  # a builtin without one
                continue
            signature.bind(*node.args, **{k.arg: k.value for k in node.keywords})


@pytest.mark.parametrize("block", [b for b in ALL if b.run_by], ids=_id)
def test_blocks_run_by_a_test_file_are_found_there(block: Block):
    """The file named by a block's marker finds the block by that marker (and runs it)."""
    assert block.lang == "python"
    marker = f"<!-- run by {block.run_by} -->"
    assert marker in (ROOT / block.run_by).read_text(encoding="utf-8")
    assert block.page.read_text(encoding="utf-8").count(marker) == 1  # the block it finds is this one


# --- shell blocks: command lines parse ------------------------------------------------------------


def commands(code: str) -> list[list[str]]:
    """The simple commands of a shell block: continuation lines joined, a ``$ `` prompt dropped,
    comments removed, split at ``&&``, ``||``, ``;`` and ``|``, leading ``VAR=value`` assignments
    and redirections dropped; a quotation may go on over several lines."""
    out, pending = [], ""
    for line in code.replace("\\\n", " ").splitlines():
        line = pending + line.strip()
        line = line[2:] if line.startswith("$ ") else line
        if not line or line.startswith("#"):
            continue
        lexer = shlex.shlex(line, posix=True, punctuation_chars="|&;<>")
        lexer.whitespace_split = True
        lexer.commenters = "#"
        cmd: list[str] = []
        try:
            tokens = list(lexer)
        except ValueError:  # a quotation that goes on over the next line
            pending = line + "\n"
            continue
        pending = ""
        k = 0
        while k < len(tokens):
            t = tokens[k]
            t = re.sub(r"\$\{?\w+\}?", "1", t)  # a shell variable stands for a number (e.g. a process index)
            if t and set(t) <= set("|&;"):
                out.append(cmd)
                cmd = []
            elif t and set(t) <= set("<>"):
                k += 1  # the redirection's target
            elif not cmd and re.match(r"^[A-Za-z_][A-Za-z0-9_]*=", t):
                pass  # an environment assignment before the command
            else:
                cmd.append(t)
            k += 1
        out.append(cmd)
    return [c for c in out if c]


@pytest.mark.parametrize("block", SHELL, ids=_id)
def test_shell_commands_parse(block: Block):
    parser = build_parser()
    for cmd in commands(block.code):
        if cmd[0] == "tensejax":
            try:
                parser.parse_args(cmd[1:])
            except InvalidInput as err:
                raise AssertionError(f"{_id(block)}: `{shlex.join(cmd)}` does not parse: {err}") from None
            except SystemExit as done:  # --help
                assert done.code == 0, f"{_id(block)}: `{shlex.join(cmd)}` does not parse"
        elif cmd[0] == "python" and len(cmd) > 1 and cmd[1].endswith(".py"):
            assert (ROOT / cmd[1]).is_file(), f"{_id(block)}: {cmd[1]} does not exist"


def test_commands_are_found():
    """The extraction sees the README's Quickstart (a guard against a parser that finds nothing)."""
    found = [c for b in SHELL if b.page.name == "README.md" for c in commands(b.code)]
    assert ["tensejax", "reproduce", "--out", "reproduce-out"] in found
    assert ["python", "-m", "pytest"] in found


# --- JSON blocks: valid JSON, and a structure description validates ---------------------------------


@pytest.mark.parametrize("block", [b for b in ALL if b.lang == "json"], ids=_id)
def test_json_block_is_valid(block: Block):
    from tensejax import structure

    data = json.loads(block.code)
    if isinstance(data, dict) and {"nodes", "members"} <= data.keys():
        structure.from_dict(data)  # raises ValueError naming the offending entry


# --- links ----------------------------------------------------------------------------------------


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    keep = "".join(c for c in heading.strip().lower() if c in " -_" or unicodedata.category(c)[0] in "LN")
    return keep.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = _prose(page.read_text(encoding="utf-8"))
    return {slug(m.group(1)) for m in re.finditer(r"^#{1,6}\s+(.+?)\s*#*\s*$", text, re.M)}


def _prose(text: str) -> str:
    """The page without its fenced code blocks (links and headings inside them do not count)."""
    return re.sub(r"^\s*(`{3,}).*?^\s*\1\s*$", "", text, flags=re.M | re.S)


LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_exist(page: Path):
    text = re.sub(r"`[^`\n]*`", "", _prose(page.read_text(encoding="utf-8")))
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(target)
        elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
            broken.append(target)
    assert not broken, f"{page.relative_to(ROOT)}: broken links {broken}"


def test_every_guide_is_linked_from_the_readme():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if f"docs/{p.name}" not in readme]
    assert not missing, f"README.md does not link {missing}"


def test_readme_is_short():
    assert len((ROOT / "README.md").read_text(encoding="utf-8").splitlines()) <= 250
