"""The whole emulated rig: designer, controller, plant and tip_tracker with config/rig_params.yaml.

    ros2 launch flexarm_ros rig.launch.py [design:=<design record>] [namespace:=<ns>] [clock:=sim|wall]

``design``: a design record (JSON) the designer loads and publishes instead of designing,
and whose beam the plant emulates and the controller judges gains on ('' = design at
start-up on the uniform-beam models). ``namespace``: pushed onto every node, so all
topics and services of one rig live under it ('' = none). ``clock``: ``sim`` (default)
runs in lockstep simulated time, the plant owning /clock and the others with
use_sim_time; ``wall`` runs in real time, as a hardware-in-the-loop rig does.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

NODES = ("designer", "controller", "plant", "tip_tracker")
DESIGN_PARAMETER = {"designer": "load_design", "controller": "design_file", "plant": "design_file"}
CLOCK_PARAMETER = {"designer": "use_sim_time", "controller": "use_sim_time", "tip_tracker": "use_sim_time",
                   "plant": "lockstep"}  # each true with clock:=sim


def generate_launch_description():
    params = os.path.join(get_package_share_directory("flexarm_ros"), "config", "rig_params.yaml")
    design = ParameterValue(LaunchConfiguration("design"), value_type=str)  # a path, never read as YAML
    simulated = ParameterValue(PythonExpression(["'", LaunchConfiguration("clock"), "' == 'sim'"]), value_type=bool)
    arguments = [
        DeclareLaunchArgument("design", default_value="",
                              description="design record for designer load_design and plant/controller "
                                          "design_file ('' = design at start-up, uniform-beam models)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of every node ('' = none)"),
        DeclareLaunchArgument("clock", default_value="sim", choices=["sim", "wall"],
                              description="sim: lockstep simulated time (the plant owns /clock); wall: real time"),
    ]
    nodes = [
        Node(package="flexarm_ros", executable=name, name=name, namespace=LaunchConfiguration("namespace"),
             parameters=[params, {CLOCK_PARAMETER[name]: simulated}]
             + ([{DESIGN_PARAMETER[name]: design}] if name in DESIGN_PARAMETER else []),
             output="screen")
        for name in NODES
    ]
    return LaunchDescription(arguments + nodes)
