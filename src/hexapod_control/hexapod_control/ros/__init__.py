"""ROS plumbing of the control package: message conversions for trajectory commands."""
