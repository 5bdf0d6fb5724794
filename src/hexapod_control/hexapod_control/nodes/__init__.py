"""ROS 2 node shells: parameters, publishers and subscriptions, conversion, one call into the
core.
"""
