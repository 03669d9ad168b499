"""The front door: every command of the README's quick start exists in the CLI (its ``--help`` parses), the README
stays short, every docs page starts with a one-line purpose, and every relative link in README.md and docs/ resolves
(files, and #anchors to headings)."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

from navsvc.cli import build_parser, main

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def _anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    return {_anchor(m.group(1)) for m in re.finditer(r"^#+ (.+)$", text, re.M)}


def _links() -> list[tuple[Path, str]]:
    out = []
    for page in PAGES:
        text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
        out += [(page, t) for t in LINK.findall(text) if not re.match(r"[a-z]+:", t)]
    return out


@pytest.mark.parametrize("page, target", _links(), ids=lambda v: v if isinstance(v, str) else v.name)
def test_relative_links_resolve(page, target):
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    assert dest.exists(), f"{page.relative_to(REPO)}: {target} does not exist"
    if anchor and dest.suffix == ".md":
        assert anchor in _anchors(dest), f"{page.relative_to(REPO)}: no heading for #{anchor} in {dest.name}"


def test_readme_is_short_and_pages_say_what_they_are_for():
    assert len((REPO / "README.md").read_text(encoding="utf-8").splitlines()) <= 220
    for page in PAGES[1:]:
        lines = page.read_text(encoding="utf-8").splitlines()
        assert lines[0].startswith("# ") and not lines[1] and lines[2].strip() and not lines[3].startswith("#"), page


def _quick_start_commands() -> list[list[str]]:
    """``navsvc ...`` lines of the README's code blocks, each cut to its subcommand path."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    cmds = []
    for block in re.findall(r"```\n(.*?)```", text, re.S):
        for line in block.splitlines():
            line = line.split("#")[0].strip()
            words = shlex.split(line) if line else []
            if words and words[0].endswith("navsvc"):
                cmds.append(words[1:])
    return cmds


def test_the_readme_names_navsvc_commands():
    assert len(_quick_start_commands()) >= 2


@pytest.mark.parametrize("argv", _quick_start_commands(), ids=" ".join)
def test_each_quick_start_command_parses(argv, capsys):
    """Each README command line parses as written (its subcommand and every flag exist), and its --help works."""
    parser, _ = build_parser()
    args = parser.parse_args(argv)
    assert callable(args.func), argv
    path = [w for w in argv[:2] if not w.startswith("-") and "/" not in w and "." not in w]
    with pytest.raises(SystemExit) as stop:
        main([*path, "--help"])
    assert stop.value.code == 0 and capsys.readouterr().out.startswith(f"usage: navsvc {' '.join(path)}")


def test_make_targets_of_the_readme_exist():
    makefile = (REPO / "Makefile").read_text(encoding="utf-8")
    for target in ("demo", "test", "readme-demo", "bench"):
        assert re.search(rf"^{re.escape(target)}:", makefile, re.M), target
