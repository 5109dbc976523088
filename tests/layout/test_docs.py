"""README.md and docs/: every relative link resolves, every `uav` subcommand named exists."""

from __future__ import annotations

import argparse
import re
import subprocess
from pathlib import Path

import pytest
from support import ROOT, UAV

from fabric.cli import build_parser

PAGES = sorted(
    [ROOT / "README.md", ROOT / "CONTRIBUTING.md", ROOT / "deploy" / "README.md",
     *(ROOT / "docs").glob("*.md")]
)  # fmt: skip
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
INLINE = re.compile(r"`([^`\n]+)`")
# a `uav` call: at the start of a line or span (after a prompt, env settings or sudo), or
# after a shell operator; its words on the same line
UAV_CALL = re.compile(
    r"(?:^|[;&|(]|^[ \t]*\$|(?:^|[ \t])(?:sudo|exec|[A-Z_]+=\S*))"
    r"[ \t]*uav((?:[ \t]+[a-z][a-z0-9-]*)+)",
    re.MULTILINE,
)
COMMENT = re.compile(r"(?:^|[ \t])#.*$", re.MULTILINE)


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lowercase, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|<[^>]+>", "", heading.strip()).lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for line in FENCE.sub("", page.read_text()).splitlines():
        if m := re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line):
            base = slug(m.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(page: Path) -> list[str]:
    text = FENCE.sub("", page.read_text())
    return [t for t in LINK.findall(text) if not re.match(r"^[a-z][a-z0-9+.-]*:", t)]


def broken_links(page: Path) -> list[str]:
    broken = []
    for target in links(page):
        path, _, fragment = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif fragment and dest.suffix == ".md" and fragment not in anchors(dest):
            broken.append(f"{target}: no heading with that anchor")
    return broken


def test_the_pages_exist() -> None:
    for name in ("vehicle", "sim", "agents", "vision", "api", "performance", "security"):
        assert (ROOT / "docs" / f"{name}.md").is_file(), name
    assert (ROOT / "README.md").stat().st_size <= 10 * 1024


def test_the_link_checker_sees_a_broken_link(tmp_path: Path) -> None:
    (tmp_path / "a.md").write_text("# Top\n[ok](a.md#top) [bad](b.md) [gone](a.md#nope)\n")
    assert broken_links(tmp_path / "a.md") == [
        "b.md: no such file",
        "a.md#nope: no heading with that anchor",
    ]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page: Path) -> None:
    assert broken_links(page) == []


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def named_commands(text: str) -> set[tuple[str, ...]]:
    """Every `uav ...` call in code (fenced blocks and inline code), as its words."""
    blocks = [m.group(0) for m in FENCE.finditer(text)]
    spans = INLINE.findall(FENCE.sub("", text))
    calls = set()
    for chunk in [COMMENT.sub("", b) for b in blocks] + spans:
        for m in UAV_CALL.finditer(chunk):
            calls.add(tuple(m.group(1).split()))
    return calls


def resolve(words: tuple[str, ...]) -> tuple[str, ...] | None:
    """The subcommand path the words name (``("agent", "croprow")``), or None if none."""
    parser, path = build_parser(), []
    for word in words:
        choices = _subcommands(parser)
        if word not in choices:
            break
        parser = choices[word]
        path.append(word)
    return tuple(path) or None


def _all_named() -> dict[tuple[str, ...], str]:
    named: dict[tuple[str, ...], str] = {}
    for page in PAGES:
        for words in named_commands(page.read_text()):
            named.setdefault(words, str(page.relative_to(ROOT)))
    return named


def test_named_commands_are_found() -> None:
    text = (
        "Run `uav agent croprow --vehicle 1`, not `the uav fabric`.\n```\n"
        "$ uav bench latency --agents 4\n# every uav command reads these\n"
        "useradd --system uav\nsudo git clone x\nUAV_FLEET=a uav ls; uav send 1 arm\n```\n"
    )
    assert named_commands(text) == {
        ("agent", "croprow"), ("bench", "latency"), ("ls",), ("send",)
    }  # fmt: skip
    assert resolve(("bench", "latency", "x")) == ("bench", "latency")
    assert resolve(("nosuch",)) is None


def test_every_named_subcommand_exists() -> None:
    unknown = {w: page for w, page in _all_named().items() if resolve(w) is None}
    assert unknown == {}


def test_every_named_subcommand_answers_help() -> None:
    paths = sorted({p for w in _all_named() if (p := resolve(w)) is not None})
    assert ("router",) in paths
    assert ("vehicle",) in paths
    for path in paths:
        done = subprocess.run(
            [*UAV, *path, "--help"], check=False, capture_output=True, text=True, cwd=ROOT
        )
        assert done.returncode == 0, (path, done.stderr[-500:])
        assert "usage: uav" in done.stdout, path
