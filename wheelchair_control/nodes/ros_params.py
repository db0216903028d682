"""
Declare a node's parameters from its :class:`~wheelchair_control.core.params.NodeSpec`.

:class:`SpecParameters` declares every parameter with a typed default and a
``ParameterDescriptor`` (description with units and range, ``FloatingPointRange`` /
``IntegerRange``, ``read_only``, choices and lengths as ``additional_constraints``), checks the
start-up values against the spec (a bad value raises :class:`ConfigError` naming the
parameter), and then handles runtime changes: the on-set callback validates the whole new set
(bounds, choices, cross-parameter checks) and refuses with a reason; the post-set callback
hands the resolved values to the node.
"""

from __future__ import annotations

import difflib
from typing import Any, Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                              ParameterException)
from rclpy.node import Node
from rclpy.parameter import Parameter

from wheelchair_control.core.errors import ConfigError
from wheelchair_control.core.params import NodeSpec, ParamSpec, ParamValue

_TYPES = {
    'bool': ParameterType.PARAMETER_BOOL,
    'int': ParameterType.PARAMETER_INTEGER,
    'double': ParameterType.PARAMETER_DOUBLE,
    'string': ParameterType.PARAMETER_STRING,
    'double_array': ParameterType.PARAMETER_DOUBLE_ARRAY,
    'int_array': ParameterType.PARAMETER_INTEGER_ARRAY,
    'string_array': ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParamSpec) -> ParameterDescriptor:
    """Return the ``ParameterDescriptor`` of one parameter of the spec."""
    desc = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type],
                               description=spec.describe(), read_only=spec.read_only)
    constraints = []
    if spec.min_value is not None or spec.max_value is not None:
        lo = -float('inf') if spec.min_value is None else spec.min_value
        hi = float('inf') if spec.max_value is None else spec.max_value
        if spec.type == 'double':
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                            to_value=float(hi), step=0.0)]
        elif spec.type == 'int':
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            constraints.append(f'each element in [{lo:g}, {hi:g}]')
    if spec.choices:
        constraints.append('one of: ' + ', '.join(spec.choices))
    if spec.length is not None:
        constraints.append(f'exactly {spec.length} elements')
    desc.additional_constraints = '; '.join(constraints)
    return desc


def _plain(value: Any) -> ParamValue:
    """Return a parameter value as plain Python (arrays as lists)."""
    if isinstance(value, (str, bool, int, float)):
        return value
    return list(value)


#: How close an unknown parameter name must be to a known one to count as its typo (difflib).
TYPO_CUTOFF = 0.8


def check_overrides(node: Node, spec: NodeSpec) -> list[str]:
    """
    Refuse a parameter given to ``node`` (``-p``, a params file) that is a typo of a known one.

    Call after the parameters are declared.  A name close to one of ``spec`` (``itc.kx`` for
    ``itc.k_x``) raises :class:`ConfigError` naming both; any other unknown name is warned on
    the node's logger (a shared params file may hold names for other nodes) and returned.  The
    overrides
    are rclpy's ``Node._parameter_overrides`` (no public accessor in rclpy 7.1;
    ``test_node_params`` fails if it goes).
    """
    overrides = getattr(node, '_parameter_overrides', None) or {}
    known = [p.name for p in spec.params]
    unknown = []
    for name in sorted(overrides):
        if node.has_parameter(name):
            continue
        close = difflib.get_close_matches(name, known, n=1, cutoff=TYPO_CUTOFF)
        if close:
            raise ConfigError(f'parameter {name!r} is not a parameter of node '
                              f'{spec.node_name!r}; did you mean {close[0]!r}?')
        unknown.append(name)
        node.get_logger().warning(f'parameter {name!r} is not a parameter of node '
                                  f'{spec.node_name!r}: ignored')
    return unknown


class SpecParameters:
    """
    The parameters of ``node`` declared from ``spec``; :attr:`values` holds the resolved map.

    Parameters
    ----------
    node:
        The node to declare on.
    spec:
        Its parameter spec (node name = params-file key).
    on_change:
        Called with the new resolved values after an accepted runtime change.
    validate:
        Extra check of a candidate value map; raise :class:`ConfigError` to refuse it.
    live:
        Names that may change at runtime (``None``: all but the read-only ones); a change of
        any other is refused with a reason.

    Raises
    ------
    ConfigError
        At start-up, for a parameter of the wrong type or out of range, or a failed
        cross-parameter check; the message names the parameter.

    """

    def __init__(self, node: Node, spec: NodeSpec,
                 on_change: Callable[[dict[str, Any]], None] | None = None,
                 validate: Callable[[dict[str, Any]], None] | None = None,
                 live: frozenset[str] | None = None) -> None:
        self._node = node
        self._live = live
        self._spec = spec
        self._specs = spec.by_name()
        self._on_change = on_change
        self._validate = validate
        raw: dict[str, Any] = {}
        for p in spec.params:
            try:
                param = node.declare_parameter(p.name, p.default, descriptor(p))
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterException) as err:
                raise ConfigError(f'parameter {p.name!r} of node {spec.node_name!r}: '
                                  f'{err}') from err
            raw[p.name] = _plain(param.value)
        self.values: dict[str, Any] = spec.resolve(raw)
        if validate is not None:
            validate(self.values)
        check_overrides(node, spec)
        node.add_on_set_parameters_callback(self._check)
        node.add_post_set_parameters_callback(self._apply)

    def _candidate(self, params: list[Parameter]) -> dict[str, Any]:
        candidate: dict[str, Any] = dict(self.values)
        for param in params:
            if param.name in self._specs:
                candidate[param.name] = _plain(param.value)
        return candidate

    def _check(self, params: list[Parameter]) -> SetParametersResult:
        if self._live is not None:
            fixed = [p.name for p in params if p.name in self._specs and p.name not in self._live
                     and _plain(p.value) != self.values[p.name]]
            if fixed:
                return SetParametersResult(
                    successful=False, reason=f'parameter {fixed[0]!r} of node '
                    f'{self._spec.node_name!r} only takes effect at start-up')
        try:
            resolved = self._spec.resolve(self._candidate(params))
            if self._validate is not None:
                self._validate(resolved)
        except (ConfigError, TypeError, ValueError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Parameter]) -> None:
        if not any(p.name in self._specs for p in params):
            return
        self.values = self._spec.resolve(self._candidate(params))
        if self._on_change is not None:
            self._on_change(dict(self.values))
