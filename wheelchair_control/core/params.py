"""
The one source of truth for parameters: a spec per node, and ROS 2 params-YAML loading.

Every parameter of every node is described once here (name, type, default, bounds, units,
read-only).  The node layer turns a :class:`ParamSpec` into an rclpy ``ParameterDescriptor``;
the offline tools validate the same YAML files against the same specs.  Parameter names use
ROS 2's dotted form (``limits.linear.max_acceleration``); nested YAML maps flatten to it.

A params file has the ROS 2 layout::

    controller:
      ros__parameters:
        controller_type: itc
        gains:
          k_x: 1.0
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Iterable, Mapping

from wheelchair_control.core.errors import ConfigError
import yaml

ParamValue = bool | int | float | str | list[float] | list[int] | list[str]

#: Parameters that rclpy declares on every node; params files may set them.
ROS_BUILTIN_PARAMS = frozenset({'use_sim_time', 'start_type_description_service'})

#: Type names of the spec, matching the ROS 2 parameter types that the node layer declares.
TYPES = ('bool', 'int', 'double', 'string', 'double_array', 'int_array', 'string_array')


@dataclass(frozen=True)
class ParamSpec:
    """
    Description of one parameter.

    Attributes
    ----------
    name:
        Dotted ROS 2 parameter name.
    type:
        One of :data:`TYPES`.
    default:
        Default value, of the declared type (doubles as ``float``).
    description:
        What the parameter does, with its units.
    units:
        SI units (``'m'``, ``'1/s'``, ``''`` when dimensionless).
    min_value, max_value:
        Inclusive bounds for numbers (and for each element of number arrays).
    choices:
        Allowed values for strings.
    read_only:
        Hardware identity or geometry: settable from a params file at start-up only.
    length:
        Required length of an array parameter, when fixed.

    """

    name: str
    type: str  # noqa: A003 - the parameter's ROS type name, the spec's vocabulary
    default: ParamValue
    description: str
    units: str = ''
    min_value: float | None = None
    max_value: float | None = None
    choices: tuple[str, ...] = ()
    read_only: bool = False
    length: int | None = None

    def __post_init__(self) -> None:
        if self.type not in TYPES:
            raise ValueError(f'{self.name}: unknown parameter type {self.type!r}')
        check_value(self, self.default)

    def describe(self) -> str:
        """Return the description with units and range, as shown in a descriptor."""
        parts = [self.description]
        if self.units:
            parts.append(f'[{self.units}]')
        if self.min_value is not None or self.max_value is not None:
            lo = '-inf' if self.min_value is None else f'{self.min_value:g}'
            hi = 'inf' if self.max_value is None else f'{self.max_value:g}'
            parts.append(f'range [{lo}, {hi}]')
        if self.choices:
            parts.append('one of ' + ', '.join(self.choices))
        return ' '.join(parts)


def _check_number(spec: ParamSpec, value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'parameter {spec.name!r}: {what} must be a number, got {value!r}')
    if spec.type in ('int', 'int_array') and not isinstance(value, int):
        raise ConfigError(f'parameter {spec.name!r}: {what} must be an integer, got {value!r}')
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(f'parameter {spec.name!r}: {what} must be finite, got {value!r}')
    if spec.min_value is not None and number < spec.min_value:
        raise ConfigError(
            f'parameter {spec.name!r}: {what} {value!r} is below the minimum {spec.min_value:g}'
            + (f' {spec.units}' if spec.units else ''))
    if spec.max_value is not None and number > spec.max_value:
        raise ConfigError(
            f'parameter {spec.name!r}: {what} {value!r} is above the maximum {spec.max_value:g}'
            + (f' {spec.units}' if spec.units else ''))
    return number


def check_value(spec: ParamSpec, value: Any) -> ParamValue:
    """
    Check ``value`` against ``spec`` and return it in canonical form.

    Integers given for a double are accepted and converted to ``float`` (YAML writes ``1`` for
    ``1.0`` often enough).  Raises :class:`ConfigError` naming the parameter and the bound.
    """
    if spec.type == 'bool':
        if not isinstance(value, bool):
            raise ConfigError(f'parameter {spec.name!r} must be true or false, got {value!r}')
        return value
    if spec.type == 'string':
        if not isinstance(value, str):
            raise ConfigError(f'parameter {spec.name!r} must be a string, got {value!r}')
        if spec.choices and value not in spec.choices:
            raise ConfigError(f'parameter {spec.name!r} must be one of '
                              f'{", ".join(spec.choices)}; got {value!r}')
        return value
    if spec.type in ('int', 'double'):
        number = _check_number(spec, value, 'value')
        return int(value) if spec.type == 'int' else number
    # arrays
    if not isinstance(value, (list, tuple)):
        raise ConfigError(f'parameter {spec.name!r} must be a list, got {value!r}')
    if spec.length is not None and len(value) != spec.length:
        raise ConfigError(f'parameter {spec.name!r} must have {spec.length} elements, '
                          f'got {len(value)}')
    if spec.type == 'string_array':
        if not all(isinstance(v, str) for v in value):
            raise ConfigError(f'parameter {spec.name!r} must be a list of strings')
        return list(value)
    numbers = [_check_number(spec, v, f'element {i}') for i, v in enumerate(value)]
    if spec.type == 'int_array':
        return [int(v) for v in value]
    return numbers


@dataclass(frozen=True)
class NodeSpec:
    """The parameters of one node, by name; the node name is also the params-file key."""

    node_name: str
    params: tuple[ParamSpec, ...]
    cross_checks: tuple[Any, ...] = field(default=())

    def by_name(self) -> dict[str, ParamSpec]:
        """Return the specs keyed by dotted name."""
        return {p.name: p for p in self.params}

    def defaults(self) -> dict[str, ParamValue]:
        """Return every default, keyed by dotted name."""
        return {p.name: p.default for p in self.params}

    def resolve(self, values: Mapping[str, Any], *, allow_unknown: bool = False
                ) -> dict[str, ParamValue]:
        """
        Merge ``values`` over the defaults, check every value and the cross-parameter checks.

        ``values`` may hold only some parameters.  Unknown names raise :class:`ConfigError`
        unless ``allow_unknown`` (ROS adds ``use_sim_time`` and the like).
        """
        specs = self.by_name()
        out = self.defaults()
        for name, value in values.items():
            if name not in specs:
                if allow_unknown or name in ROS_BUILTIN_PARAMS:
                    continue
                raise ConfigError(f'unknown parameter {name!r} for node {self.node_name!r}')
            out[name] = check_value(specs[name], value)
        for check in self.cross_checks:
            check(out)
        return out


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten nested maps into dotted names: ``{'a': {'b': 1}}`` -> ``{'a.b': 1}``."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def unflatten(values: Mapping[str, Any]) -> dict[str, Any]:
    """Nest dotted names back into maps (inverse of :func:`flatten`)."""
    tree: dict[str, Any] = {}
    for name, value in values.items():
        node = tree
        *parents, leaf = name.split('.')
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return tree


def read_params_file(path: str | Path) -> dict[str, dict[str, Any]]:
    """
    Read a ROS 2 params YAML file into ``{node_name: {dotted_name: value}}``.

    Accepts ``/**`` and ``/node`` style keys as ROS does (a leading ``/`` is dropped).  Raises
    :class:`ConfigError` with a one-line reason for unreadable or malformed files.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except OSError as err:
        raise ConfigError(f'cannot read params file {str(path)!r}: {err.strerror}') from err
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise ConfigError(f'params file {str(path)!r} is not valid YAML: '
                          f'{str(err).splitlines()[0]}') from err
    if not isinstance(data, Mapping):
        raise ConfigError(f'params file {str(path)!r} must map node names to '
                          f'"ros__parameters"')
    out: dict[str, dict[str, Any]] = {}
    for node_key, body in data.items():
        if not isinstance(body, Mapping) or 'ros__parameters' not in body:
            raise ConfigError(f'params file {str(path)!r}: node {node_key!r} has no '
                              f'"ros__parameters" map')
        params = body['ros__parameters']
        if params is None:
            params = {}
        if not isinstance(params, Mapping):
            raise ConfigError(f'params file {str(path)!r}: "ros__parameters" of {node_key!r} '
                              f'must be a map')
        name = str(node_key).lstrip('/')
        out.setdefault(name, {}).update(flatten(params))
    return out


def params_for_node(files: Iterable[str | Path], node_name: str) -> dict[str, Any]:
    """
    Collect the values for ``node_name`` from params files, later files winning.

    Entries under ``/**`` (every node) apply first, then those under the node's own name.
    """
    merged: dict[str, Any] = {}
    for path in files:
        content = read_params_file(path)
        merged.update(content.get('**', {}))
        merged.update(content.get(node_name, {}))
    return merged


def write_params_file(path: str | Path, nodes: Mapping[str, Mapping[str, Any]],
                      header: str = '') -> None:
    """Write ``{node_name: {dotted_name: value}}`` as a ROS 2 params file (doubles as floats)."""
    tree = {name: {'ros__parameters': unflatten(values)} for name, values in nodes.items()}
    text = yaml.safe_dump(tree, sort_keys=False, default_flow_style=None)
    if header:
        text = ''.join(f'# {line}\n' if line else '#\n' for line in header.splitlines()) + text
    Path(path).write_text(text, encoding='utf-8')
