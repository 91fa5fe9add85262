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
    new = [f'{name}:{n}' for name, n in offenders]
    assert not new, (f'{MISSING_DESIGN_NOTES} is not in the repository; cite the docs/ file '
                     f'that holds the explanation instead: {new}')


# Underscored names of the standard library and of namedtuples that are public API.
_PUBLIC_UNDERSCORED = {'_exit', '_asdict', '_replace', '_fields', '_make', '_getframe'}


def test_no_module_reads_another_objects_underscored_names():
    """Encapsulation: `obj._name` only on self or cls (or the class's own name inside
    it), and no `from module import _name`. A module that needs another's internals gets a
    public method or property instead."""
    import ast
    offenders = []
    for path in tracked_files():
        if path.suffix != '.py' or not path.is_file():
            continue
        tree = ast.parse(path.read_text(), filename=str(path))
        classes = {node.name for node in ast.walk(tree) if isinstance(node, ast.ClassDef)}
        where = str(path.relative_to(REPO_ROOT))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                name = node.attr
                owner = node.value
                if not name.startswith('_') or name.startswith('__') \
                        or name in _PUBLIC_UNDERSCORED:
                    continue
                if isinstance(owner, ast.Name) and owner.id in ({'self', 'cls'} | classes):
                    continue
                if isinstance(owner, ast.Call) and getattr(owner.func, 'id', '') == 'super':
                    continue
                offenders.append(f'{where}:{node.lineno} .{name}')
            elif isinstance(node, ast.ImportFrom):
                offenders += [f'{where}:{node.lineno} import {alias.name}'
                              for alias in node.names
                              if alias.name.startswith('_') and not alias.name.startswith('__')]
    assert not offenders, offenders


def test_no_test_or_package_imports_the_benchmarks():
    """Benchmarks may change freely: the suite and the packages never import bench/ (the
    shared measurement harness is test/helpers/run_harness.py)."""
    import re
    uses_bench = re.compile(r"""(['"]bench['"]|from bench_|import bench_)""")
    offenders = [str(path.relative_to(REPO_ROOT)) for path in tracked_files()
                 if path.suffix == '.py' and path.parts[len(REPO_ROOT.parts)] in ('test', 'src')
                 and path.resolve() != Path(__file__).resolve()
                 and uses_bench.search(path.read_text(errors='replace'))]
    assert not offenders, f'these import bench/: {offenders}'
