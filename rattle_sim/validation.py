"""Validation at the boundary: files and values in, one-line errors out.

Every file a user hands rattle_sim (a preset, a params file, a study or a
targets file) and every command-line value passes through a pydantic schema
here.  A failure becomes one :class:`~rattle_sim.errors.ParameterError` that
names the field path and the value as the user wrote it, or a
:class:`~rattle_sim.errors.ConfigError` for a file that cannot be read.
"""

from dataclasses import dataclass
import difflib
from importlib import resources
from pathlib import Path
import re
import typing
from typing import Any, Callable, Dict, Sequence, Type, TypeVar, Union

import pydantic
import yaml

from rattle_sim.errors import ConfigError, ParameterError

__all__ = ['Document', 'field_path', 'read_document', 'read_yaml', 'shipped_descriptions',
           'shipped_names', 'validate']

Schema = TypeVar('Schema', bound=pydantic.BaseModel)


def field_path(location: Sequence[Union[str, int]]) -> str:
    """Return a pydantic error location as a dotted path with indices, e.g. ``a.b[2]``."""
    path = ''
    for part in location:
        if isinstance(part, int):
            path += f'[{part}]'
        elif path:
            path += f'.{part}'
        else:
            path = str(part)
    return path


def validate(schema: Type[Schema], data: Any, *, source: Union[str, None] = None,
             prefix: str = '') -> Schema:
    """Return ``data`` validated by ``schema``; raise one ParameterError on the first failure.

    :param schema: the pydantic model class
    :param data: the raw data (parsed YAML, a dict of command-line values, ...)
    :param source: where the data came from (a file path), prefixed to the field path
    :param prefix: a path prefix inside the source, e.g. ``cells[3]``
    :raises ParameterError: naming ``source: prefix.path``, the value and the reason
    """
    try:
        return schema.model_validate(data)
    except pydantic.ValidationError as exc:
        errors = exc.errors(include_url=False)
        # A misspelt key also makes the right one missing: name the misspelling first.
        error = next((e for e in errors if e['type'] == 'extra_forbidden'), errors[0])
        location = [part for part in error['loc'] if part != '[key]']
        path = field_path([p for p in (prefix,) if p] + location)
        value = None if error['type'] == 'missing' else error.get('input')
        reason = _REASONS.get(error['type'], error['msg'])
        if reason.startswith('Value error, '):
            reason = reason[len('Value error, '):]
        if reason.startswith('Input should be '):
            reason = 'must be ' + reason[len('Input should be '):]
        if error['type'] == 'extra_forbidden':
            reason += _key_hint(schema, location)
        if source:
            path = f'{source}: {path}' if path else str(source)
        raise ParameterError(path, value, reason) from None


#: Plain reasons for pydantic's error types (the others keep pydantic's message).
_REASONS = {
    'missing': 'is missing',
    'extra_forbidden': 'unknown key',
    'model_type': 'must be a mapping',
    'model_attributes_type': 'must be a mapping',
    'dict_type': 'must be a mapping',
    'list_type': 'must be a list',
    'tuple_type': 'must be a list',
    'string_type': 'must be a string',
}


def _key_hint(schema: Type[pydantic.BaseModel], location: Sequence[Union[str, int]]) -> str:
    """Return '; did you mean ...' (or the keys allowed) for an unknown key at ``location``."""
    node: Any = schema
    for part in location[:-1]:
        node = _child(node, part)
    node = _unwrap(node)
    if not (isinstance(node, type) and issubclass(node, pydantic.BaseModel)):
        return ''
    allowed = list(node.model_fields)
    close = difflib.get_close_matches(str(location[-1]), allowed, n=1)
    if close:
        return f'; did you mean {close[0]!r}?'
    return f'; expected one of {", ".join(allowed)}'


def _unwrap(node: Any) -> Any:
    """Return the type inside ``Annotated[...]`` and ``Optional[...]``."""
    while True:
        origin = typing.get_origin(node)
        if origin is typing.Annotated:
            node = typing.get_args(node)[0]
        elif origin is Union:
            members = [a for a in typing.get_args(node) if a is not type(None)]
            node = members[0] if len(members) == 1 else None
        else:
            return node


def _child(node: Any, part: Union[str, int]) -> Any:
    """Return the type found at ``part`` inside the type ``node`` (None if unknown)."""
    node = _unwrap(node)
    if isinstance(node, type) and issubclass(node, pydantic.BaseModel):
        field = node.model_fields.get(part) if isinstance(part, str) else None
        return None if field is None else field.annotation
    origin, args = typing.get_origin(node), typing.get_args(node)
    if origin in (list, tuple, set, frozenset) and args:
        return args[0]
    if origin is dict and len(args) == 2:
        return args[1]
    return None


class _Loader(yaml.SafeLoader):
    """PyYAML's safe loader, reading ``1e4`` and ``2.7e8`` as numbers (YAML 1.2).

    PyYAML follows YAML 1.1, whose floats need a dot and a signed exponent, so it
    reads ``2.7e8`` as the string '2.7e8'.
    """


_Loader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$'),
    list('-+0123456789.'))


def read_yaml(source: Union[str, Path], text: Union[str, None] = None) -> Any:
    """Parse a YAML file (or ``text``), turning every failure into a one-line ConfigError.

    :param source: file path (read unless ``text`` is given); used in messages
    :param text: the YAML text, if already read
    :return: the parsed document; an empty document gives ``{}``
    """
    try:
        if text is None:
            text = Path(source).read_text(encoding='utf-8')
        data = yaml.load(text, Loader=_Loader)  # a SafeLoader: no arbitrary objects
    except UnicodeDecodeError as exc:
        raise ConfigError(f'{source}: not a UTF-8 text file (byte {exc.start}: '
                          f'{exc.object[exc.start:exc.start + 1]!r})') from None
    except IsADirectoryError:
        raise ConfigError(f'{source}: is a directory, not a YAML file') from None
    except OSError as exc:
        raise ConfigError(f'{source}: cannot read: {exc.strerror or exc}') from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f': line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        raise ConfigError(f'{source}{where}: malformed YAML: {problem}') from None
    except (ValueError, RecursionError) as exc:  # e.g. a NUL byte, absurd nesting
        raise ConfigError(f'{source}: malformed YAML: {str(exc).splitlines()[0]}') from None
    return {} if data is None else data


@dataclass(frozen=True)
class Document:
    """A YAML document read from a shipped data file or from a user's file.

    :param raw: the parsed YAML
    :param source: where it came from, for messages (``builtin:NAME`` or the path)
    :param text: its text ('' if it could not be read as text)
    :param directory: the folder of a user's file (relative paths in it start there), or None
    :param default_name: the name it goes by when it names none itself
    """

    raw: Any
    source: str
    text: str
    directory: Union[Path, None]
    default_name: str


def _shipped_folder(folder: str):
    return resources.files('rattle_sim').joinpath('data', folder)


def shipped_names(folder: str) -> list:
    """Return the names of the YAML files shipped in ``rattle_sim/data/<folder>``, sorted."""
    return sorted(e.name[:-len('.yaml')] for e in _shipped_folder(folder).iterdir()
                  if e.name.endswith('.yaml'))


def shipped_descriptions(folder: str, load: Callable[[str], Any]) -> Dict[str, str]:
    """Return ``{name: description}`` of the documents shipped in ``rattle_sim/data/<folder>``.

    :param load: the loader of one document by its shipped name (it validates it); the
        result has ``name`` and ``description``
    """
    result = {}
    for name in shipped_names(folder):
        document = load(name)
        result[document.name] = document.description
    return result


def read_document(name: str, folder: str, kind: str) -> Document:
    """Read a shipped document by name (in ``rattle_sim/data/<folder>``), or a file by path.

    :param name: a shipped name, or the path of a YAML file
    :param folder: the shipped documents' folder, e.g. ``studies``
    :param kind: what the documents are, for messages, e.g. ``study``
    :raises ConfigError: if there is no such document, or it cannot be read or parsed
    """
    entry = _shipped_folder(folder).joinpath(f'{name}.yaml')
    if '/' not in name and not name.endswith(('.yaml', '.yml')) and entry.is_file():
        text = entry.read_text('utf-8')
        return Document(read_yaml(f'builtin:{name}', text), f'builtin:{name}', text, None, name)
    path = Path(name)
    if not path.exists():
        raise ConfigError(f'{name}: no such {kind} file, and not a shipped one '
                          f'(shipped: {", ".join(shipped_names(folder))})')
    text = None
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError):
        pass  # read_yaml reports it in one line
    raw = read_yaml(path, text)
    return Document(raw, str(path), text or '', path.resolve().parent, path.stem)
