"""The JIT helpers: the cache key over the compiled modules, inlined pieces, bundles."""

import ast
from functools import lru_cache
from pathlib import Path
import shutil
from typing import NamedTuple

import numpy as np

from rattle_sim import jit
from rattle_sim.jit import borrowed, COMPILED_MODULES, jitable, njit, source_fingerprint

#: The package's folder.
PACKAGE = Path(jit.__file__).resolve().parent

#: Decorators that make a kernel (numba's, and the package's own in rattle_sim.jit).
KERNEL_DECORATORS = {'njit', 'jit', 'jitable', 'register_jitable', 'overload', 'intrinsic',
                     'overload_method', 'generated_jit', 'vectorize', 'guvectorize', 'cfunc'}


def _module_path(name: str):
    """Return the source of dotted module ``name`` relative to the package, or None."""
    parts = name.split('.')
    if parts[0] != 'rattle_sim':
        return None
    base = PACKAGE.joinpath(*parts[1:])
    for path in (base.with_suffix('.py'), base / '__init__.py'):
        if path.is_file():
            return path.relative_to(PACKAGE).as_posix()
    return None


def _dotted(path: str) -> str:
    name = 'rattle_sim.' + path[:-len('.py')].replace('/', '.')
    return name[:-len('.__init__')] if name.endswith('.__init__') else name


@lru_cache(maxsize=None)
def _scope(path: str) -> tuple:
    """Return a module's top-level names, its imports ``{alias: (module, name)}`` and its tree."""
    tree = ast.parse((PACKAGE / path).read_text('utf-8'))
    defined, imports = set(), {}
    package = _dotted(path) if path.endswith('__init__.py') else _dotted(path).rpartition('.')[0]
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defined.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            defined.update(n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                imports[alias.asname or alias.name.split('.')[0]] = (alias.name, None)
        elif isinstance(node, ast.ImportFrom):
            module = node.module or ''
            if node.level:
                module = '.'.join(package.split('.')[:len(package.split('.')) - node.level + 1]
                                  + ([module] if module else []))
            for alias in node.names:
                imports[alias.asname or alias.name] = (module, alias.name)
    return defined, imports, tree


def _alias_of_module(path: str, name: str):
    """Return the package module that ``name`` stands for in module ``path``, or None."""
    defined, imports, _ = _scope(path)
    if name in defined or name not in imports:
        return None
    module, attr = imports[name]
    return _module_path(module if attr is None else f'{module}.{attr}')


def _origin(path: str, name: str, depth: int = 0):
    """Return the module (path) that defines ``name`` as seen from module ``path``, or None."""
    defined, imports, _ = _scope(path)
    if name in defined:
        return path
    if name not in imports or depth > 10:
        return None
    module = _alias_of_module(path, name)
    if module is not None:
        return module
    source = _module_path(imports[name][0])
    return None if source is None else _origin(source, imports[name][1], depth + 1)


def _is_kernel(node: ast.AST) -> bool:
    if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
        return False
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, 'id', '')
        if name.lstrip('_') in KERNEL_DECORATORS:
            return True
    return False


def _read_by(path: str, kernel: ast.AST) -> set:
    """Return the package modules whose names a kernel reads (functions, constants)."""
    found = set()
    for node in ast.walk(kernel):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Load):
            found.add(_origin(path, node.id))
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            module = _alias_of_module(path, node.value.id)
            if module is not None:   # ``module.name``: the module that defines the name
                found.add(_origin(module, node.attr) or module)
    return found - {None}


def compiled_modules() -> set:
    """Return the modules that define kernels or whose names the kernels read."""
    result = set()
    for source in sorted(PACKAGE.rglob('*.py')):
        path = source.relative_to(PACKAGE).as_posix()
        kernels = [node for node in ast.walk(_scope(path)[2]) if _is_kernel(node)]
        if kernels:
            result.add(path)
        for kernel in kernels:
            result |= _read_by(path, kernel)
    return result


def test_the_key_covers_exactly_the_modules_that_hold_compiled_code() -> None:
    """Every module with a kernel, or a name a kernel reads, is in the key, and no other."""
    found = compiled_modules()
    assert 'solve/exact.py' in found and 'jit.py' in found   # the scan sees the kernels
    assert 'model/schema.py' not in found
    assert set(COMPILED_MODULES) == found, (
        f'missing from the key: {sorted(found - set(COMPILED_MODULES))}, '
        f'in the key without compiled code: {sorted(set(COMPILED_MODULES) - found)}')


def test_editing_a_module_without_compiled_code_keeps_the_key(tmp_path: Path) -> None:
    """A docstring edit in schema.py (or any module outside the key) does not recompile."""
    copy = tmp_path / 'rattle_sim'
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns('__pycache__'))
    key = source_fingerprint(copy)
    assert key == source_fingerprint()
    for source in sorted(copy.rglob('*.py')):
        path = source.relative_to(copy).as_posix()
        text = source.read_text('utf-8')
        source.write_text(text.replace('"""', '"""Edited. ', 1) + '\n# edited\n', 'utf-8')
        changed = source_fingerprint(copy) != key
        source.write_text(text, 'utf-8')
        assert changed == (path in COMPILED_MODULES), path


class _Bundle(NamedTuple):
    first: np.ndarray
    second: np.ndarray


@jitable(inline=True)
def _fill(bundle, values):
    """Write ``values`` into the bundle's second array through its name, in a loop."""
    for k in range(values.shape[0]):
        bundle.second[k] = values[k]


@njit
def _piece_writes(arrays, scratch, values):
    bundle = _Bundle(*borrowed(arrays))
    _fill(bundle, values)
    local = _Bundle(scratch[0:2], scratch[2:5])   # a bundle of slices built here
    _fill(local, values)
    return 0


def test_stores_through_a_bundles_arrays_land_in_an_inlined_piece() -> None:
    """A bundle's arrays are the caller's memory: no store into them is dead code."""
    values = np.array([1.0, 2.0, 3.0])
    arrays = (np.zeros(2), np.zeros(3))
    scratch = np.zeros(6)
    _piece_writes(arrays, scratch, values)
    assert arrays[1].tolist() == values.tolist()
    assert scratch.tolist() == [0.0, 0.0, 1.0, 2.0, 3.0, 0.0]


def test_an_inlined_function_is_the_function_from_python() -> None:
    """Called from Python, an inlined kernel runs as plain Python, with its name and doc."""
    assert _fill.__name__ == '_fill' and 'second array' in _fill.__doc__
    bundle = _Bundle(np.zeros(1), np.zeros(2))
    _fill(bundle, np.array([4.0, 5.0]))
    assert bundle.second.tolist() == [4.0, 5.0]


@jitable(inline=True)
def _add(a, b):
    total = a + b
    return total


@jitable(inline=True)
def _double_then_add(a, b):
    a = a * 2.0          # a parameter the function assigns: the caller's variable keeps
    return _add(a, b)


@njit
def _calls_pieces(x, values):
    first = _add(x, 1.0) + _double_then_add(x, 2.0)
    _fill(_Bundle(values[0:1], values[1:3]), values[3:5])
    return first, x


def test_inlined_pieces_take_their_arguments_as_the_caller_passes_them() -> None:
    """A piece's parameters are the caller's variables, unless the piece assigns them."""
    values = np.array([0.0, 0.0, 0.0, 7.0, 8.0])
    assert _calls_pieces(2.0, values) == (3.0 + 6.0, 2.0)
    assert values.tolist() == [0.0, 7.0, 8.0, 7.0, 8.0]
