"""simulator_lifecycle_node: simulator_node as a managed (lifecycle) node, node name ``simulator_node``.

The same topics, parameters and parameter files as simulator_node (pcr_ros.simulator_node); the node
starts *unconfigured*: configure builds the plant (robot file or plant file) and warms the kernels up;
activate subscribes and publishes; deactivate stops publishing (the plant keeps its state); cleanup
frees the plant. See pcr_ros.lifecycle and msgs_doc/README.md.
"""

from __future__ import annotations

from pcr_ros.lifecycle import ManagedPhases
from pcr_ros.runtime import run_nodes
from pcr_ros.simulator_node import PARAMS, SimulatorNode

TITLE = (
    "simulator_lifecycle_node: managed simulator_node (lifecycle: configure, activate, deactivate, "
    "cleanup); std_msgs/Float64MultiArray tensions -> platform_position / platform_pose"
)


class SimulatorLifecycleNode(ManagedPhases, SimulatorNode):
    """simulator_node under lifecycle control; nothing is published unless active."""

    SPECS = PARAMS
    KIND = "simulator"

    def __init__(self, node_name: str = "simulator_node", **kwargs):
        ManagedPhases.__init__(self, node_name, **kwargs)


def main(argv=None) -> int:
    return run_nodes([SimulatorLifecycleNode], argv, TITLE, PARAMS)


if __name__ == "__main__":
    import sys

    sys.exit(main())
