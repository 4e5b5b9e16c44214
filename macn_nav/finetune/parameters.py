"""
ROS parameters derived from settings dataclasses, and params files read back (ROS-free).

``learner_node`` declares :func:`parameters` of :class:`~macn_nav.finetune.config.LearnerConfig`
and :class:`~macn_nav.finetune.config.LearnerNodeSettings` and builds them from the values
(:func:`build_settings`); ``macn_learn_bag --config`` reads the same params file
(:func:`read_params_file`) into the same settings. The rules, from the dataclass fields:

* name: the field's name; the fields of a nested dataclass field come under ``<name>.``, or
  under its ``metadata['prefix']``; its ``metadata['fixed']`` names fields that are not
  parameters (they keep the default's value);
* default: the dataclass default (a nested field's default holds its fields' defaults);
* description: the field's docstring, on one line;
* range: ``metadata['range']`` ``(low, high)``, inclusive, or a nested field's
  ``metadata['ranges'][name]``.
"""

import ast
from dataclasses import fields, is_dataclass, replace
from functools import lru_cache
import inspect
import textwrap
from typing import Dict, List, Mapping, NamedTuple, Optional, Sequence, Tuple, Union

from macn_nav.finetune.config import LearningError
from macn_nav.params_files import read_yaml
import yaml

Value = Union[bool, int, float, str]
SCALARS = (bool, int, float, str)


class Parameter(NamedTuple):
    """One ROS parameter of a settings dataclass."""

    name: str
    """Dotted ROS name."""

    path: Tuple[str, ...]
    """Field names from the dataclass down to the value."""

    default: Value
    """The dataclass default, of the parameter's type."""

    description: str
    """The field's docstring, on one line."""

    bounds: Optional[Tuple[float, float]]
    """Inclusive range ``(low, high)`` of a number, or None."""


@lru_cache(maxsize=None)
def field_docs(cls) -> Dict[str, str]:
    """Docstrings of the fields of dataclass ``cls``, each on one line, by field name."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {statement.target.id: ' '.join(inspect.cleandoc(following.value.value).split())
            for statement, following in zip(body, body[1:])
            if isinstance(statement, ast.AnnAssign) and isinstance(statement.target, ast.Name)
            and isinstance(following, ast.Expr) and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)}


def parameters(cls, default=None) -> List[Parameter]:
    """Return the parameters of dataclass ``cls`` (defaults from ``default``, else ``cls()``)."""
    default = cls() if default is None else default
    docs = field_docs(cls)
    result = []
    for item in fields(cls):
        value = getattr(default, item.name)
        if is_dataclass(item.type):
            prefix = item.metadata.get('prefix', f'{item.name}.')
            ranges = item.metadata.get('ranges', {})
            result += [inner._replace(name=prefix + inner.name, path=(item.name,) + inner.path,
                                      bounds=inner.bounds or ranges.get(inner.name))
                       for inner in parameters(item.type, value)
                       if inner.path[0] not in item.metadata.get('fixed', ())]
        elif item.type in SCALARS and item.name in docs:
            result.append(Parameter(item.name, (item.name,), item.type(value), docs[item.name],
                                    item.metadata.get('range')))
        else:
            raise TypeError(f'{cls.__name__}.{item.name} cannot be a parameter: it needs a '
                            'docstring and a bool, int, float, str or dataclass type')
    return result


def _checked(parameter: Parameter, value, source: str) -> Value:
    kind = type(parameter.default)
    if kind is float and type(value) is int:
        value = float(value)  # YAML and ROS read 1 as an integer
    if type(value) is not kind:
        raise LearningError(f'{source}: {parameter.name} must be of type {kind.__name__}, got '
                            f'{value!r}')
    if parameter.bounds is not None and not parameter.bounds[0] <= value <= parameter.bounds[1]:
        low, high = parameter.bounds
        raise LearningError(f'{source}: {parameter.name} must be in [{low}, {high}], got '
                            f'{value!r}')
    return value


def _replaced(default, changes: dict):
    return replace(default, **{name: _replaced(getattr(default, name), change)
                               if isinstance(change, dict) else change
                               for name, change in changes.items()})


def build_settings(values: Mapping[str, Value], source: str, classes: Sequence[type]) -> list:
    """
    One instance of each of ``classes`` from parameter values by name (missing: the default).

    :raises LearningError: naming ``source``: a name that is no parameter of any of them, a
        value of the wrong type or out of its range, or settings a dataclass refuses.
    """
    tables = [{parameter.name: parameter for parameter in parameters(cls)} for cls in classes]
    unknown = sorted(set(values).difference(*tables))
    if unknown:
        known = sorted(set().union(*tables))
        raise LearningError(f'{source}: unknown parameters {unknown} (known: {known})')
    result = []
    for cls, table in zip(classes, tables):
        changes = {}
        for name in table.keys() & values.keys():
            parameter = table[name]
            branch = changes
            for key in parameter.path[:-1]:
                branch = branch.setdefault(key, {})
            branch[parameter.path[-1]] = _checked(parameter, values[name], source)
        try:
            result.append(_replaced(cls(), changes))
        except ValueError as error:  # LearningError, RLError: refused by __post_init__
            raise LearningError(f'{source}: {error}') from None
    return result


def _flattened(section: dict, prefix: str = '') -> Dict[str, Value]:
    values = {}
    for key, value in section.items():
        if isinstance(value, dict):
            values.update(_flattened(value, f'{prefix}{key}.'))
        else:
            values[f'{prefix}{key}'] = value
    return values


def parse_assignment(text: str) -> Tuple[str, Value]:
    """
    ``(name, value)`` of a ``NAME:=VALUE`` override, the value read as YAML (as ``ros2 run``).

    :raises LearningError: no ``:=``, no name, or a value that is not one YAML scalar.
    """
    name, separator, value = text.partition(':=')
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError:
        parsed = None
    if not separator or not name or not isinstance(parsed, SCALARS):
        raise LearningError(f'{text!r} is not NAME:=VALUE with one bool, number or string')
    return name, parsed


def read_params_file(path, node_name: str) -> Dict[str, Value]:
    """
    Read the parameters a ROS params file sets for ``node_name``, by dotted name.

    Its ``/**`` section (every node) first, then those of ``node_name`` in any namespace
    (``node_name``, ``/node_name``, ``/robot/node_name``), later ones overriding; nested
    mappings under ``ros__parameters`` are dotted names, as rcl reads them.

    :raises LearningError: unreadable, not YAML, or no ``ros__parameters`` for the node.
    """
    data = read_yaml(path, LearningError)
    sections = sorted((key for key in (data if isinstance(data, dict) else ())
                       if key == '/**' or str(key).split('/')[-1] == node_name),
                      key=lambda key: key != '/**')
    values = {}
    for key in sections:
        section = data[key]
        if not (isinstance(section, dict) and isinstance(section.get('ros__parameters'), dict)):
            raise LearningError(f'{path}: {key} holds no ros__parameters mapping')
        values.update(_flattened(section['ros__parameters']))
    if not sections:
        raise LearningError(f'{path} sets no ros__parameters for {node_name}')
    return values
