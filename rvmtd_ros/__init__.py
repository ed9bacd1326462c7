"""rvmtd_ros: the navigation task and the ROS 2 nodes."""
