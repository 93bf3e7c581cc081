"""Bag tooling of the rig: record the graph, replay one node's inputs, report a run.

* :mod:`.types` -- the rosbags typestore with ``needle_interfaces`` registered;
* :mod:`.recorder` -- the ROS-free recorder core (raw CDR into rosbag2/MCAP);
* :mod:`.recorder_node` -- the DDS side of ``needle record``;
* :mod:`.reading` -- reading a bag back with rosbags and with the mcap readers;
* :mod:`.compare` -- field-by-field message comparison with tolerances;
* :mod:`.replay` -- feed a node its recorded inputs on sim time, compare outputs;
* :mod:`.report` -- plots and ``summary.json`` from a bag, no ROS graph needed.

Nothing here imports rclpy at package import.
"""

__all__: list[str] = []
