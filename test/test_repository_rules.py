"""Rules the repository's own files keep, checked over every tracked file.

A reader has only the repository: a comment or a doc that sends them to a file that is not
in it (the design notes the project started from were never committed) is a dead end, so
such a reference must not come back.
"""
import subprocess
from pathlib import Path

import pytest

from conftest import REPO_ROOT

# Spelled in two parts so that this file does not match its own rule.
MISSING_DESIGN_NOTES = 'DESIGN' + '.md'

# Files that still cite them and that this change could not edit (their owners change
# them at the same time; the replacement is docs/control_law.md). The test insists they
# still do, so an entry has to go once its file is fixed.
PENDING: set = set()


def tracked_files():
    try:
        out = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO_ROOT, check=True,
                             capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip('not a git checkout: no list of tracked files')
    return [REPO_ROOT / name for name in out.decode().split('\0') if name]


def test_no_file_cites_the_design_notes_that_are_not_in_the_repository():
    this = Path(__file__).resolve()
    offenders = []
    for path in tracked_files():
        if path.resolve() == this or not path.is_file():
            continue
        text = path.read_bytes().decode('utf-8', errors='replace')
        offenders += [(str(path.relative_to(REPO_ROOT)), n)
                      for n, line in enumerate(text.splitlines(), 1)
                      if MISSING_DESIGN_NOTES in line]
    new = [f'{name}:{n}' for name, n in offenders if name not in PENDING]
    assert not new, (f'{MISSING_DESIGN_NOTES} is not in the repository; cite the docs/ file '
                     f'that holds the explanation instead: {new}')
    fixed = PENDING - {name for name, _ in offenders}
    assert not fixed, f'{sorted(fixed)} no longer cite {MISSING_DESIGN_NOTES}: remove from PENDING'
