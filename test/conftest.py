"""Test-session set-up: every rclpy process of the suite stays on this machine, on a domain of its own.

Set here, at import, before any test imports rclpy, and inherited by every
subprocess a test starts; never left to the caller's shell.
"""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
os.environ.setdefault("RCUTILS_LOGGING_USE_STDOUT", "0")
