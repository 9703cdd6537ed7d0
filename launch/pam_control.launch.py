r"""Launch one PAM joint's graph: drivers, controller, reference generator (and the fake rig).

    ros2 launch pam_control pam_control.launch.py                      # fake rig (pam_unix bus)
    ros2 launch pam_control pam_control.launch.py use_fake_hardware:=false \\
        can_interface:=socketcan can_channel:=can0                       # a real rig

Every node runs in a process of its own (``ros2 run`` style) under ``namespace`` with its
``config/<node>.yaml`` and then the joint description ``config/joint.yaml``; the CAN-side
nodes share ``can_interface``/``can_channel``. With the fake
rig the bus is ``pam_unix`` (pam_control.canbus.unixbus: machine-local, cross-process) and the
drivers start ``driver_delay`` s after it, so that their modules answer when they configure.
The reference generator waits (``autostart: false``) for ``~/start`` or a planner's
``trajectory``; ``trajectory_topic`` remaps that input. Written for a ROS 2 install (launch
and launch_ros are not installed in the pip environment); test/test_launch.py checks every
executable, parameter file and remapping it names.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, TimerAction
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

PACKAGE = "pam_control"


def generate_launch_description() -> LaunchDescription:
    """Build the graph of msg_docs/README.md (one joint)."""
    config = os.path.join(get_package_share_directory(PACKAGE), "config")
    joint = os.path.join(config, "joint.yaml")  # the joint description, after each node's file
    namespace = LaunchConfiguration("namespace")
    use_fake = LaunchConfiguration("use_fake_hardware")
    can_params = {"can.interface": LaunchConfiguration("can_interface"),
                  "can.channel": LaunchConfiguration("can_channel")}

    def drivers() -> list[Node]:
        return [
            Node(package=PACKAGE, executable="angle_sensor", name="angle_sensor",
                 namespace=namespace, output="screen",
                 parameters=[os.path.join(config, "angle_sensor.yaml"), joint, can_params]),
            Node(package=PACKAGE, executable="valve_driver", name="valve_driver",
                 namespace=namespace, output="screen",
                 parameters=[os.path.join(config, "valve_driver.yaml"), joint, can_params]),
        ]

    return LaunchDescription([
        DeclareLaunchArgument("namespace", default_value="pam",
                              description="namespace of the joint's nodes and topics"),
        DeclareLaunchArgument("use_fake_hardware", default_value="true",
                              description="start fake_hardware (the simulated rig)"),
        DeclareLaunchArgument("can_interface", default_value="pam_unix",
                              description="python-can interface (pam_unix, socketcan, pcan, ...)"),
        DeclareLaunchArgument("can_channel", default_value="pam0",
                              description="CAN channel (pam0 for pam_unix, can0, ...)"),
        DeclareLaunchArgument("driver_delay", default_value="2.0",
                              description="with the fake rig: seconds before the drivers start"),
        DeclareLaunchArgument("trajectory_topic", default_value="trajectory",
                              description="topic of the planner's JointTrajectory input"),
        DeclareLaunchArgument("mode", default_value="afsmc",
                              description="controller mode (afsmc, smc, pid, ...)"),
        Node(package=PACKAGE, executable="fake_hardware", name="fake_hardware",
             namespace=namespace, output="screen", condition=IfCondition(use_fake),
             parameters=[os.path.join(config, "fake_hardware.yaml"), joint, can_params]),
        TimerAction(period=LaunchConfiguration("driver_delay"), actions=drivers(),
                    condition=IfCondition(use_fake)),
        GroupAction(drivers(), condition=UnlessCondition(use_fake)),
        Node(package=PACKAGE, executable="afsmc_controller", name="afsmc_controller",
             namespace=namespace, output="screen",
             parameters=[os.path.join(config, "afsmc_controller.yaml"), joint,
                         {"mode": LaunchConfiguration("mode")}]),
        Node(package=PACKAGE, executable="reference_generator", name="reference_generator",
             namespace=namespace, output="screen",
             parameters=[os.path.join(config, "reference_generator.yaml"), joint,
                         {"autostart": False}],
             remappings=[("trajectory", LaunchConfiguration("trajectory_topic"))]),
    ])
