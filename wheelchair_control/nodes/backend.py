"""
What ``wheelchair-bringup`` and its platform back-ends share, so that neither imports the other.

:class:`BackendSetup` is what a back-end reads of a resolved bring-up
(:class:`wheelchair_control.nodes.bringup.Bringup` is one); :data:`Backend` is the type of a
back-end's builder; the params files are found by
:func:`wheelchair_control.core.config_files.config_dir`.  ``bringup`` imports the back-ends (such
as :mod:`wheelchair_control.nodes.sim_can`), and they import only this module of it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Protocol

from rclpy.context import Context
from rclpy.node import Node
from rclpy.parameter import Parameter

#: The simulation params files, in the order they are read.
SIM_PARAMS_FILES = ('controller.yaml', 'trajectory_publisher.yaml', 'sim_platform.yaml')


class BackendSetup(Protocol):
    """
    What a back-end builder reads of a resolved bring-up.

    ``params`` maps node name to its resolved values; ``params_files`` are the files they came
    from, in order; :meth:`parameters` gives a node's ROS parameter overrides.
    """

    @property
    def params(self) -> dict[str, dict[str, Any]]:
        """Return the resolved parameters by node name."""

    @property
    def params_files(self) -> list[Path]:
        """Return the params files of the bring-up, in the order they are read."""

    def parameters(self, node: str) -> list[Parameter]:
        """Return the parameter overrides of ``node``."""


#: A back-end's builder: ``(setup, context) -> nodes`` that stand for the chair.
Backend = Callable[[BackendSetup, Context | None], list[Node]]
