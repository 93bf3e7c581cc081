"""The ``needle`` command: verbs that parse, call needle_core or the ROS graph, and print."""
