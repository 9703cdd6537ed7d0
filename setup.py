"""Build script of the pam_control ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "pam_control"

EXECUTABLES = {
    "valve_driver": "pam_control.nodes.valve_driver:main",
    "angle_sensor": "pam_control.nodes.angle_sensor:main",
    "reference_generator": "pam_control.nodes.reference_generator:main",
    "afsmc_controller": "pam_control.nodes.afsmc_controller:main",
    "fake_hardware": "pam_control.nodes.fake_hardware:main",
    "bringup": "pam_control.bringup:main",
    "experiments": "pam_control.experiments.cli:main",
    "identify": "pam_control.launcher.identify:main",
}

CAN_INTERFACES = {
    "pam_unix": "pam_control.canbus.unixbus:UnixSocketBus",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "LICENSE", "README.md"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/eds", glob("config/eds/*.eds")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/msg_docs", glob("msg_docs/*.md")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="pam_control maintainers",
    maintainer_email="pam-control@example.org",
    description="AFSMC control of an antagonistic pneumatic-artificial-muscle joint (ROS 2).",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()],
        # python-can interface plugins: can.Bus(interface="pam_unix") / can.interface:=pam_unix
        "can.interface": [f"{name} = {target}" for name, target in CAN_INTERFACES.items()],
    },
)
