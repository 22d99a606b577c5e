"""inverse_lifecycle_node: inverse_node as a managed (lifecycle) node, node name ``inverse_node``.

The same topics, parameters and parameter files as inverse_node (pcr_ros.inverse_node); the node
starts *unconfigured* and is driven by lifecycle transitions (``ros2 lifecycle set /inverse_node
configure`` then ``activate``; launch/hardware.launch.py does both unless ``autostart:=false``):
configure loads the model, the robot and the workspace and warms every kernel path up; activate
subscribes and publishes; deactivate ramps every tension to ``tension_min`` at the slew limit, then
publishes nothing; cleanup frees what configure made. See pcr_ros.lifecycle and msgs_doc/README.md.
"""

from __future__ import annotations

import numpy as np

from pcr_ros.inverse_node import PARAMS, InverseNode
from pcr_ros.lifecycle import ManagedPhases
from pcr_ros.runtime import run_nodes

TITLE = (
    "inverse_lifecycle_node: managed inverse_node (lifecycle: configure, activate, deactivate = release "
    "to tension_min at the slew limit, cleanup); geometry_msgs/Point targets -> the robot's tendon tensions"
)


class InverseLifecycleNode(ManagedPhases, InverseNode):
    """inverse_node under lifecycle control; nothing is published unless active."""

    SPECS = PARAMS
    KIND = "inverse"

    def __init__(self, node_name: str = "inverse_node", **kwargs):
        ManagedPhases.__init__(self, node_name, **kwargs)

    def _send(self, command: np.ndarray, v: dict) -> None:
        if self._active:  # e.g. a bounds change while inactive re-publishes nothing
            InverseNode._send(self, command, v)

    def _listen_to_measurements(self, on: bool) -> None:
        if self._active:  # feedback_enabled set while inactive: subscribed at the next activate
            InverseNode._listen_to_measurements(self, on)


def main(argv=None) -> int:
    return run_nodes([InverseLifecycleNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())
