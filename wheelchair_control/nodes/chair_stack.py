"""
``chair_stack``: the chair's three nodes in one process on one executor (issue 11's CPU budget).

``ros2 run wheelchair_control chair_stack --ros-args --params-file controller_chair.yaml
--params-file trajectory_publisher_chair.yaml --params-file can_bridge.yaml
-r pose:=localization/pose``

The same :class:`~.controller.Controller`, :class:`~.can_bridge.CanBridge` and
:class:`~.trajectory_publisher.TrajectoryPublisher` as their own executables, with the same
names, topics, services and parameters (each params file's key is its node's name; ``-r``
remappings apply to every node of the process: only the controller has a ``pose``), spun by
one :func:`~.common.make_executor` executor (:class:`~.lean_executor.LeanExecutor`).  One
process instead of three saves each process's own rclpy/DDS wakes and the executor's fixed
cost per wake; the bridge's SYNC and feedback threads stay its own, off the executor.  A
callback that blocks (a lifecycle transition of the bridge: configure boots the drives, up to
``drives.boot_timeout_s``) holds up the other two nodes meanwhile; the controller's stale-input
rules and the bridge's watchdog still apply on every message after it.  Bad configuration of
any node stops the process at start-up with a message naming the parameter (status 2).
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Sequence

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

from wheelchair_control.can.bridge_params import (CAN_BRIDGE, check_controller_matches_bridge,
                                                  CONTROLLER_FOLLOWS_BRIDGE)
from wheelchair_control.core.param_specs import CONTROLLER, TRAJECTORY_PUBLISHER
from wheelchair_control.nodes.can_bridge import CanBridge
from wheelchair_control.nodes.common import spin_nodes, usage
from wheelchair_control.nodes.controller import Controller
from wheelchair_control.nodes.trajectory_publisher import TrajectoryPublisher

SUMMARY = ('controller, can_bridge and trajectory_publisher in one process on one executor '
           '(the parameters of each: its own executable).')


class ChairStack:
    """
    The three nodes of the chair, built in ``context`` (each with its own parameters).

    Parameters
    ----------
    context:
        The rclpy context of all three (its global arguments: params files, remappings).
    namespace:
        Namespace of the three nodes (``''``: the context's, from ``-r __ns:=``).
    overrides:
        Parameters by node name (``controller``, ``can_bridge``, ``trajectory_publisher``)
        that win over the params files: ``{dotted_name: value}``.

    """

    def __init__(self, context: Context | None = None, namespace: str = '',
                 overrides: dict[str, dict[str, Any]] | None = None) -> None:
        overrides = overrides or {}
        self.nodes: list[Node] = []

        def build(factory: Callable[..., Node], name: str) -> Any:
            kwargs: dict[str, Any] = {'context': context} if context is not None else {}
            if namespace:
                kwargs['namespace'] = namespace
            kwargs['parameter_overrides'] = [Parameter(k, value=v)
                                             for k, v in overrides.get(name, {}).items()]
            node = factory(**kwargs)
            self.nodes.append(node)
            return node
        try:
            self.bridge: CanBridge = build(CanBridge, CAN_BRIDGE.node_name)
            self.controller: Controller = build(Controller, CONTROLLER.node_name)
            self.trajectory: TrajectoryPublisher = build(TrajectoryPublisher,
                                                         TRAJECTORY_PUBLISHER.node_name)
            # one process holds both: refuse a controller whose copy of the bridge's jerk
            # limits is not the bridge's, as chair.launch.py does with the two files
            check_controller_matches_bridge(
                {n: self.controller.get_parameter(n).value for n in CONTROLLER_FOLLOWS_BRIDGE},
                {n: self.bridge.get_parameter(n).value
                 for n in CONTROLLER_FOLLOWS_BRIDGE.values()})
        except BaseException:
            self.destroy()
            raise

    def destroy(self) -> None:
        """Destroy the nodes, the bridge last (it stops the drives)."""
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes = []


def run(args: Sequence[str] | None = None, namespace: str = '',
        overrides: dict[str, dict[str, Any]] | None = None,
        on_ready: Callable[[ChairStack], None] | None = None) -> int:
    """
    Initialise rclpy, spin the stack until SIGINT or shutdown; return the exit status.

    ``args``: command-line arguments, ``--ros-args`` included; ``on_ready(stack)`` is called
    once the nodes are built, before spinning (benchmarks).
    """
    argv = list(sys.argv if args is None else args)

    def build() -> list[Node]:
        stack = ChairStack(namespace=namespace, overrides=overrides)
        if on_ready is not None:
            try:
                on_ready(stack)
            except BaseException:
                stack.destroy()
                raise
        return stack.nodes  # the bridge first: spin_nodes destroys it last

    return spin_nodes(argv, build)


def main(args: list[str] | None = None) -> int:
    """Run the ``chair_stack`` executable (``--help``: the parameters of the three nodes)."""
    argv = list(sys.argv if args is None else args)
    own = argv[:argv.index('--ros-args')] if '--ros-args' in argv else argv
    if '--help' in own or '-h' in own:
        print(f'usage: chair_stack [--ros-args --params-file FILE.yaml ...]\n\n{SUMMARY}\n')
        for spec in (CONTROLLER, CAN_BRIDGE, TRAJECTORY_PUBLISHER):
            print(usage(spec, f'node {spec.node_name}:') + '\n')
        return 0
    return run(argv)


if __name__ == '__main__':
    raise SystemExit(main())
