"""The README's package graph says what each package may import; the sources keep to it."""
import ast
import re

from conftest import REPO_ROOT

SUITE = re.compile(r'\biso_[a-z_]+\b')


def readme_graph() -> dict:
    """{package: set of suite packages it may import} from the README's graph block."""
    text = (REPO_ROOT / 'README.md').read_text()
    block = text.split('What each package may import', 1)[1].split('```')[1]
    graph, current = {}, None
    for line in block.splitlines():
        if line.startswith('iso_'):              # a package's line: name, what, <- deps
            current = line.split()[0]
            graph[current] = set(SUITE.findall(line.split('<-', 1)[-1])) \
                if '<-' in line else set()
        elif current is not None:               # a continuation of the deps (or the text)
            graph[current] |= set(SUITE.findall(line))
    for name in graph:
        graph[name].discard(name)
    return graph


def imported_suite_packages(package: str) -> set:
    found = set()
    for path in (REPO_ROOT / 'src' / package).rglob('*.py'):
        if 'build' in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module] if isinstance(node, ast.ImportFrom) and node.module \
                and not node.level else []
            found |= {n.split('.')[0] for n in names if n.startswith('iso_')}
    return found - {package}


def test_the_readme_graph_names_every_package_and_the_imports_keep_to_it():
    graph = readme_graph()
    packages = {p.parent.name for p in (REPO_ROOT / 'src').glob('*/package.xml')}
    assert set(graph) == packages
    for package in packages:
        extra = imported_suite_packages(package) - graph[package]
        assert not extra, f'{package} imports {sorted(extra)}, which the README graph forbids'
