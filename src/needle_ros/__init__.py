"""The rig's nodes' shared rclpy plumbing (the core, needle_core, stays ROS-free)."""
