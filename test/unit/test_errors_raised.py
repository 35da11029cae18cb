"""Every error the package raises derives from RattleSimError (read from the sources)."""

import ast
import builtins
import importlib
from pathlib import Path

import rattle_sim
from rattle_sim import errors
from rattle_sim.errors import RattleSimError

PACKAGE = Path(rattle_sim.__file__).parent

#: Raised on purpose and not errors of the package: an abstract method's contract, and an
#: interruption (a study stopped by Ctrl-C keeps what it finished).
ALLOWED = (NotImplementedError, KeyboardInterrupt)


def _raised_names(tree: ast.AST):
    """Yield (line, name) of every ``raise Name(...)`` / ``raise module.Name(...)``."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Raise) and node.exc is not None:
            exc = node.exc.func if isinstance(node.exc, ast.Call) else node.exc
            if isinstance(exc, ast.Name):
                yield node.lineno, exc.id
            elif isinstance(exc, ast.Attribute):
                yield node.lineno, exc.attr


def _resolve(module, name: str):
    """Return the class a raised name means in ``module``, or None for a local variable."""
    for space in (module, errors, builtins):
        value = getattr(space, name, None)
        if isinstance(value, type) and issubclass(value, BaseException):
            return value
    return None


def test_every_raised_exception_class_derives_from_rattle_sim_error():
    offenders, checked = [], 0
    for path in sorted(PACKAGE.rglob('*.py')):
        dotted = '.'.join(path.relative_to(PACKAGE.parent).with_suffix('').parts)
        dotted = dotted.removesuffix('.__init__')
        module = importlib.import_module(dotted)
        for line, name in _raised_names(ast.parse(path.read_text(), str(path))):
            cls = _resolve(module, name)
            if cls is None or issubclass(cls, ALLOWED):
                continue
            checked += 1
            if not issubclass(cls, RattleSimError):
                offenders.append(f'{path.relative_to(PACKAGE.parent)}:{line}: raise {name}')
    assert checked > 200  # the walk found the raises (about 270 today)
    assert not offenders, '\n'.join(offenders)


def test_the_check_finds_a_builtin_error():
    tree = ast.parse('def f():\n    raise ValueError("x")\n')
    [(line, name)] = list(_raised_names(tree))
    assert (line, name) == (2, 'ValueError')
    assert not issubclass(_resolve(errors, name), RattleSimError)
