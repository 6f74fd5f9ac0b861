"""The tracked files speak of the project only: no iteration numbers, no words of the team's process.

Every file ``git ls-files`` lists (binaries, ``tests/golden/`` and this file left out) is searched,
case-insensitive, for the phrases below; a phrase broken over two lines counts too. Pure: no ROS.
"""
from __future__ import annotations

import re
import shutil
import subprocess

import pytest
from conftest import REPO

PATTERNS = (
    r"\bstops?[\s-]+[0-9]+",  # "stop 25", "stops 1-4", "stop-28"
    r"(?:this|next|earlier|previous)\s+stops?\b",  # "this stop", "the next stop", "earlier stops'"
    r"the\s+issue",
    r"issue's",
    r"the\s+contract",
    r"contract's",
    # "contract order", "interface contract", CONTRACT_TOPICS, _subscribe_contract; not the
    # muscle words (cocontract_ridge, co-contraction, co_contraction, contracted, contracting).
    r"(?<![a-z-])contract(?!ion|il|ed|ing)",
    r"ADDED_LATER",
    r"new\s+defaults?",
    r"iteration\s+[0-9]",
    r"closing\s+note",
    r"as\s+written\s+before",
)
WORDING = re.compile("|".join(f"(?:{p})" for p in PATTERNS), re.IGNORECASE)
SKIPPED_DIRS = ("tests/golden/",)
THIS_FILE = "tests/test_wording.py"


def _tracked_files() -> list[str]:
    git = shutil.which("git")
    if git is None:
        pytest.skip("git is not installed: the tracked files cannot be listed")
    inside = subprocess.run([git, "rev-parse", "--is-inside-work-tree"], cwd=REPO, capture_output=True, text=True)
    if inside.returncode != 0 or inside.stdout.strip() != "true":
        pytest.skip(f"{REPO} is not a git checkout: the tracked files cannot be listed")
    listed = subprocess.run([git, "ls-files", "-z"], cwd=REPO, capture_output=True, check=True)
    return [name for name in listed.stdout.decode("utf-8", "surrogateescape").split("\0") if name]


def _text(name: str) -> str | None:
    """The file's text, or None for a binary, a file missing from the working tree or not a file."""
    path = REPO / name
    if path.is_symlink() or not path.is_file():
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def wording_hits(name: str, text: str) -> list[str]:
    """``file:line: phrase`` for every match in ``text`` (the line where the phrase starts)."""
    return [f"{name}:{text.count(chr(10), 0, m.start()) + 1}: {' '.join(m.group(0).split())}"
            for m in WORDING.finditer(text)]


def test_the_patterns_find_what_they_are_meant_to_and_no_more():
    assert wording_hits("f", "a\nas in stop\n25 and stops 1-4, stop-28;\nthe new default") == [
        "f:2: stop 25", "f:3: stops 1", "f:3: stop-28", "f:4: new default"]
    assert wording_hits("f", "The Issue's goal; THE CONTRACT's order; ADDED_LATER = {}") == [
        "f:1: The Issue", "f:1: THE CONTRACT", "f:1: ADDED_LATER"]
    assert wording_hits("f", "8 joints, contract order; the interface contract\nCONTRACT_TOPICS = ()\n"
                             "def _subscribe_contract(self):\nthis stop; the next stop; Earlier stops' numbers") == [
        "f:1: contract", "f:1: contract", "f:2: CONTRACT", "f:3: contract", "f:4: this stop", "f:4: next stop",
        "f:4: Earlier stops"]
    assert not wording_hits("f", "the hard stops [-0.9, 0.9]; its extension stop (-52); solver iterations; "
                                 "the learner session; stopped at 3; nonstop 3")
    assert not wording_hits("f", "cocontract_ridge = COCONTRACT_RIDGE; lifted by co-contraction; co_contraction; "
                                 "the muscle contracted; contracting tendons; a contractile element; "
                                 "the leg stops at its hard stop; the next stopped trial")


def test_no_tracked_file_speaks_of_iterations_or_the_teams_process():
    hits = []
    for name in _tracked_files():
        if name == THIS_FILE or name.startswith(SKIPPED_DIRS):
            continue
        text = _text(name)
        if text is not None:
            hits += wording_hits(name, text)
    assert not hits, f"{len(hits)} phrase(s) of iterations or process in tracked files:\n" + "\n".join(hits)
