"""ROS plumbing of the simulation: the MCAP topic recorder and the machine's markers."""
