"""The README as a user meets it: its commands parse, its links lead somewhere, its walkthrough runs.

The walkthrough ("Your own data") is the one fenced ``bash`` block after the marker
``<!-- walkthrough -->``; it is run verbatim with bash in an empty folder, ``negfb`` taken
from the project's ``.venv/bin``. Every other ``negfb`` line of a fenced block must parse
with the real parser, so that an option renamed in the code cannot leave the README behind.
"""

from __future__ import annotations

import csv
import math
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from negfb import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The docs the README's sections moved to; their links are checked as the README's are.
MOVED_DOCS = ("docs/results.md", "docs/method.md", "docs/formats.md")
WALKTHROUGH_MARKER = "<!-- walkthrough -->"
#: Command lines that hold a placeholder (``...``) and so cannot parse; every other line must.
PLACEHOLDER_LINES = frozenset(
    {
        "negfb feedback --out runs/simple --resume ...same options...",
    }
)
#: The README is a guide; the tables and the mathematics live in docs/.
MAX_README_LINES = 350


def _fenced_blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced code block of a Markdown text, in order."""
    return re.findall(r"^```([^\n`]*)\n(.*?)^```", text, flags=re.MULTILINE | re.DOTALL)


def _command_lines(text: str) -> list[str]:
    """Every ``negfb`` command line of the fenced blocks: continuations joined, comments dropped."""
    commands = []
    for language, body in _fenced_blocks(text):
        if language.strip() in ("python", "toml"):
            continue
        joined = re.sub(r"\\\n\s*", " ", body)
        for line in joined.splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] in ("negfb", ".venv/bin/negfb"):
                commands.append(" ".join(["negfb", *words[1:]]))
    return commands


def _walkthrough(text: str) -> str:
    """The body of the bash block that follows the walkthrough marker."""
    assert text.count(WALKTHROUGH_MARKER) == 1, f"{WALKTHROUGH_MARKER} must mark exactly one block"
    after = text.split(WALKTHROUGH_MARKER, 1)[1]
    match = re.match(r"\s*```bash\n(.*?)^```", after, flags=re.MULTILINE | re.DOTALL)
    assert match, f"no ```bash block right after {WALKTHROUGH_MARKER}"
    return match.group(1)


def _slug(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces as hyphens."""
    text = heading.strip().lower().replace("`", "")
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(markdown: Path) -> set[str]:
    """The anchors of a Markdown file's headings (outside code blocks)."""
    text = re.sub(r"^```.*?^```", "", markdown.read_text(), flags=re.MULTILINE | re.DOTALL)
    return {_slug(h) for h in re.findall(r"^#{1,6} (.+)$", text, flags=re.MULTILINE)}


def _broken_links(markdown: Path, root: Path = ROOT) -> list[str]:
    """Relative links of a Markdown file whose file (or heading anchor) does not exist, or lies outside ``root``."""
    text = re.sub(r"^```.*?^```", "", markdown.read_text(), flags=re.MULTILINE | re.DOTALL)
    broken = []
    for target in re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", text):
        if re.match(r"[a-z]+:", target):
            continue  # a URL, not a file of the repository
        path, _, anchor = target.partition("#")
        file = (markdown.parent / path).resolve() if path else markdown
        if not file.exists():
            broken.append(f"{target}: no such file")
        elif anchor and file.suffix == ".md" and anchor not in _anchors(file):
            broken.append(f"{target}: no heading with that anchor in {file.name}")
        elif not file.is_relative_to(root):
            broken.append(f"{target}: outside the repository")
    return broken


def test_every_negfb_command_line_of_the_readme_parses():
    commands = _command_lines(README.read_text())
    assert len(commands) >= 10, commands  # the walkthrough's and the Commands section's
    parser = build_parser()
    unparsed = []
    for command in commands:
        if "..." in command:
            assert command in PLACEHOLDER_LINES, (
                f"a placeholder line not listed in PLACEHOLDER_LINES: {command}"
            )
            continue
        try:
            parser.parse_args(shlex.split(command)[1:])
        except SystemExit:
            unparsed.append(command)
    assert not unparsed, "README command lines the parser refuses:\n" + "\n".join(unparsed)


def test_the_placeholder_lines_are_still_in_the_readme():
    commands = _command_lines(README.read_text())
    assert PLACEHOLDER_LINES <= set(commands), PLACEHOLDER_LINES - set(commands)


def test_a_command_line_the_parser_refuses_is_caught():
    """The check above could fail: an unknown option on a README-like line is refused."""
    line = _command_lines("```\nnegfb feedback --task planar_simple --no-such-option 3\n```\n")
    assert line == ["negfb feedback --task planar_simple --no-such-option 3"]
    with pytest.raises(SystemExit):
        build_parser().parse_args(shlex.split(line[0])[1:])


@pytest.mark.parametrize("name", ["README.md", *MOVED_DOCS])
def test_every_relative_link_leads_to_a_file_of_the_repository(name):
    assert not _broken_links(ROOT / name)


def test_a_broken_link_is_found(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(
        "# Title\n\n[ok](page.md#title) [gone](missing.md) [bad anchor](page.md#nowhere)\n"
    )
    assert [b.split(":")[0] for b in _broken_links(page, tmp_path)] == [
        "missing.md",
        "page.md#nowhere",
    ]


def test_the_readme_stays_a_guide():
    lines = README.read_text().count("\n")
    assert lines <= MAX_README_LINES, f"README.md has {lines} lines; move detail to docs/"


def _venv_bin() -> Path:
    """The project's scripts folder: ``.venv/bin``, else that of the interpreter running the tests."""
    venv = ROOT / ".venv" / "bin"
    return venv if (venv / "negfb").exists() else Path(sys.executable).parent


@pytest.mark.slow  # a 5-trial feedback run and a plan: 30 s of CPU, 105 s on 2 shared cores
@pytest.mark.timeout(1500)  # beyond the run's own 1200 s limit below, which then says more
def test_the_walkthrough_runs_verbatim_and_writes_a_plan(tmp_path):
    script = _walkthrough(README.read_text())
    assert "my_plan.csv" in script and "runs/mine" in script
    bin_dir = _venv_bin()
    env = dict(
        os.environ, PATH=f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", MPLBACKEND="Agg"
    )
    env.pop("PYTHONPATH", None)  # negfb as installed, not the test run's import path
    negfb = shutil.which("negfb", path=env["PATH"])
    assert negfb is not None and Path(negfb).parent == bin_dir, negfb
    done = subprocess.run(
        ["bash", "-euo", "pipefail", "-c", script],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    with open(tmp_path / "my_plan.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "x", "y"]
    assert len(rows) > 2 and all(math.isfinite(float(v)) for row in rows[1:] for v in row)
    for name in ("results.json", "cycles.jsonl", "success.png", "trial.png", "config.json"):
        assert (tmp_path / "runs" / "mine" / name).is_file(), name  # the outputs the README names
