"""The repository stands alone: a clone of it holds everything its tests, docs and code use.

The project was started beside a folder of shared material (the thesis, the contract, the test data).
A user who clones the project has none of that, so no file of the project may point at it: the data
the tests read lives in ``tests/data`` (with its PROVENANCE.md), the contract in ``docs/api.md``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

# Built from pieces so that this file does not match itself.
_SHARED = "sha" + "red"
OUTSIDE_REFERENCE = re.compile(rf"\.\./{_SHARED}\b|\b{_SHARED}/(docs|data|seed|hooks)\b"
                               rf"|ROADAHEAD_{_SHARED.upper()}_DATA")


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    dest = tmp_path_factory.mktemp("clone") / "roadahead"
    subprocess.run(["git", "clone", "--quiet", "--no-local", str(ROOT), str(dest)], check=True,
                   capture_output=True, timeout=120)
    return dest


def test_no_file_of_a_clone_refers_outside_it(clone):
    offenders = []
    for path in sorted(p for p in clone.rglob("*") if p.is_file() and ".git" not in p.relative_to(clone).parts):
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue  # binary data
        for number, line in enumerate(text.splitlines(), 1):
            if OUTSIDE_REFERENCE.search(line):
                offenders.append(f"{path.relative_to(clone)}:{number}: {line.strip()[:120]}")
    assert not offenders, "files that point outside the repository:\n" + "\n".join(offenders)


def test_a_clone_has_the_test_data_and_the_contract(clone):
    data = clone / "tests" / "data"
    provenance = (data / "PROVENANCE.md").read_text(encoding="utf-8")
    folders = sorted(p.name for p in data.iterdir() if p.is_dir())
    assert folders, "tests/data holds no data set"
    for name in folders:
        assert f"`{name}/`" in provenance, f"tests/data/{name} has no row in PROVENANCE.md"
    for doc in ("api.md", "method.md", "architecture.md"):
        assert (clone / "docs" / doc).stat().st_size > 1000, doc


def test_the_pattern_catches_what_it_must():
    # The check above is only as good as its pattern: it must see each way the outside was named.
    for line in (f"roadahead profile analyze ../{_SHARED}/data/michalsorel-iri/profile_1.txt",
                 f"see ``{_SHARED}/docs/method.md``", f"``{_SHARED}/seed``", f"ROADAHEAD_{_SHARED.upper()}_DATA"):
        assert OUTSIDE_REFERENCE.search(line), line
    assert not OUTSIDE_REFERENCE.search("the chain's own tables, shared by every processor")
