"""The package's layers: imports point downward only, and no module imports in a circle.

Each subpackage (or top-level module) of ``rattle_sim`` has a rank; a module may
import from its own subpackage and from lower ranks only.  Every import counts,
also one inside a function: a lazy import still ties the two modules together.
"""

import ast
from pathlib import Path

import rattle_sim

PACKAGE = Path(rattle_sim.__file__).resolve().parent

#: The rank of each part of the package, lowest first.
LAYERS = (
    ('rattle_sim', 'rattle_sim.errors'),
    ('rattle_sim.jit', 'rattle_sim.validation'),
    ('rattle_sim.model',),
    ('rattle_sim.solve',),
    ('rattle_sim.orbits',),
    ('rattle_sim.live', 'rattle_sim.plots'),
    ('rattle_sim.paper', 'rattle_sim.studies'),
    ('rattle_sim.calibration',),
    ('rattle_sim.ros',),
    ('rattle_sim.bench', 'rattle_sim.testing'),
    ('rattle_sim.cli',),
    ('rattle_sim.docs',),  # the docs machinery reads everything, the parsers included
)
RANK = {part: rank for rank, parts in enumerate(LAYERS) for part in parts}


def _module_name(path: Path) -> str:
    parts = ('rattle_sim',) + path.relative_to(PACKAGE).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob('*.py')}


def _imports(path: Path) -> set:
    """Return the rattle_sim modules that a source file imports (``from a import b``: a.b)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith('rattle_sim'))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module and \
                node.module.startswith('rattle_sim'):
            for alias in node.names:
                child = f'{node.module}.{alias.name}'
                found.add(child if child in MODULES else node.module)
    return found


GRAPH = {name: _imports(path) for name, path in MODULES.items()}


def _part(module: str) -> str:
    parts = module.split('.')
    return '.'.join(parts[:2]) if len(parts) > 1 else module


def test_every_part_of_the_package_has_a_layer():
    assert {_part(m) for m in MODULES} == set(RANK)


def test_imports_point_downward_only():
    upward = sorted(f'{m} imports {t}' for m, targets in GRAPH.items() for t in targets
                    if _part(t) != _part(m) and RANK[_part(t)] >= RANK[_part(m)])
    assert not upward


def test_no_module_imports_in_a_circle():
    """A depth-first walk of the module graph finds no cycle.

    (Importing ``rattle_sim.cli.args`` runs ``rattle_sim/cli/__init__.py`` first, which is
    not an edge of the graph.)
    """
    state, cycles = {}, []

    def visit(module: str, path: list) -> None:
        state[module] = 'open'
        for target in sorted(GRAPH.get(module, ())):
            if target not in GRAPH or target == module:
                continue
            if state.get(target) == 'open':
                cycles.append(path[path.index(target):] + [target])
            elif target not in state:
                visit(target, path + [target])
        state[module] = 'done'

    for module in sorted(GRAPH):
        if module not in state:
            visit(module, [module])
    assert not cycles


def test_only_the_script_imports_the_nodes_entry_point():
    """``rattle_sim.ros.node.main`` starts a node: scripts/sim_node is its one caller."""
    callers = []
    for name, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.ImportFrom) and node.module == 'rattle_sim.ros.node' and \
                    any(a.name == 'main' for a in node.names):
                callers.append(name)
    assert callers == []
    assert 'from rattle_sim.ros.node import main' in \
        (PACKAGE.parent / 'scripts' / 'sim_node').read_text()
