"""Test-session set-up: every rclpy process of the suite stays on this machine, on a domain of its own.

Set here, at import, before any test imports rclpy, and inherited by every
subprocess a test starts; never taken from the caller's shell (which may share
its domain with another run).
"""

import os

from flexarm_ros.rig import choose_domain_id

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_DOMAIN_ID"] = str(choose_domain_id())
