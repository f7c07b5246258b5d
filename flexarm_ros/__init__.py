"""Mechatronic co-design of a single-link flexible arm, and its ROS 2 rig."""
