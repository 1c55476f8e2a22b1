"""The documentation's own rules: a short README, short sentences, no lab notes inside the
packages, and no shipped file that points at issues or closing notes a user cannot read."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
MAX_README_LINES = 250
MAX_SENTENCE_WORDS = 40
#: an issue number, or a closing note, in any shipped file
FORBIDDEN = re.compile(r"\bissues?\s*#?\s*\d+|closing\s+notes?", re.IGNORECASE)
SHIPPED_TEXT = {".md", ".yml", ".yaml", ".py", ".json", ".txt", ".csv", ".xml", ".toml", ".cfg"}


def prose_paragraphs(text: str) -> list[str]:
    """The README's prose as paragraphs: fenced code blocks, tables and headings are left out,
    each list item starts a paragraph, and the lines of a paragraph are joined."""
    paragraphs: list[str] = []
    current: list[str] = []
    in_code = False

    def close() -> None:
        if current:
            paragraphs.append(" ".join(current))
            current.clear()

    for raw in text.splitlines():
        line = raw.strip()
        if line.startswith("```"):
            close()
            in_code = not in_code
            continue
        if in_code or not line or line.startswith("|") or line.startswith("#"):
            close()
            continue
        if re.match(r"([*-]|\d+\.)\s", line):
            close()
        current.append(line)
    close()
    return paragraphs


def sentences(paragraph: str) -> list[str]:
    """A paragraph cut after each '.', '!' or '?' that a space (or the end) follows."""
    return [s for s in re.split(r"(?<=[.!?])\s+", paragraph) if s.strip()]


def shipped_files() -> list[Path]:
    """Text files that ship, that the project writes for its users, or that it keeps (tests,
    notes, scripts): every one a user can read."""
    files = [README]
    files += [p for p in (ROOT / "agents").rglob("*") if p.suffix in {".md", ".yml", ".yaml"}]
    files += list((ROOT / "agents" / "trained").glob("*/*.json"))
    for folder in ("alice_gym", "demos", "benchmarks", "docs", "tests"):
        files += [p for p in (ROOT / folder).rglob("*")
                  if p.is_file() and p.suffix in SHIPPED_TEXT and "__pycache__" not in p.parts]
    return sorted(set(files) - {Path(__file__).resolve()})


def test_sentence_splitting_skips_code_and_tables():
    text = "# Title\n\nOne. Two words here.\n\n```sh\na b c d e f.\n```\n| a | b |\n* item one\n* two"
    paragraphs = prose_paragraphs(text)
    assert paragraphs == ["One. Two words here.", "* item one", "* two"]
    assert sentences(paragraphs[0]) == ["One.", "Two words here."]
    assert sentences("`alice_gym.core.metrics` says why.") == ["`alice_gym.core.metrics` says why."]


def test_readme_is_at_most_250_lines():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines"


def test_readme_sentences_are_at_most_40_words():
    long = [s for p in prose_paragraphs(README.read_text(encoding="utf-8"))
            for s in sentences(p) if len(s.split()) > MAX_SENTENCE_WORDS]
    assert not long, "\n".join(f"{len(s.split())} words: {s}" for s in long)


def test_readme_starts_with_the_two_set_up_commands():
    text = README.read_text(encoding="utf-8")
    first_block = text.split("```", 2)[1]
    assert "make demo" in first_block and "make test" in first_block


@pytest.mark.parametrize("package", ["alice_gym", "agents"])
def test_no_notes_files_inside_the_packages(package):
    notes = [p.relative_to(ROOT).as_posix() for p in (ROOT / package).rglob("*")
             if p.is_file() and "notes" in p.name.lower()]
    assert not notes, f"notes belong in docs/notes/: {notes}"


def test_the_notebook_has_an_index_naming_every_entry():
    index = (ROOT / "docs" / "notes" / "README.md").read_text(encoding="utf-8")
    for entry in (ROOT / "docs" / "notes").glob("*.md"):
        if entry.name != "README.md":
            assert entry.name in index, entry.name
    assert (ROOT / "docs" / "notes" / "2026-12-learned-low-level-manipulator.md").is_file()


def test_no_shipped_file_mentions_issues_or_closing_notes():
    hits = []
    for path in shipped_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if FORBIDDEN.search(line):
                hits.append(f"{path.relative_to(ROOT).as_posix()}:{number}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits)


def test_forbidden_pattern():
    assert FORBIDDEN.search("see issue 15") and FORBIDDEN.search("(issue #17)")
    assert FORBIDDEN.search("the closing notes of the ALICE issue")
    assert not FORBIDDEN.search("an issue with the grip") and not FORBIDDEN.search("issues")


#: an absolute path of a machine (a POSIX root folder, a home, a Windows drive)
_ABSOLUTE = re.compile(r"(?<![\w.])(/(?:work|tmp|home|root|Users|var|opt)/|[A-Za-z]:\\)")


def test_shipped_records_hold_paths_relative_to_the_repo():
    """The shipped models' and curves' JSON name files relative to the checkout."""
    found = []
    for path in sorted((ROOT / "agents").rglob("*.json")):
        for lineno, line in enumerate(path.read_text().splitlines(), 1):
            if _ABSOLUTE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{lineno}")
    assert not found, found
