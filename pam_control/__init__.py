"""ROS 2 control of an antagonistic pneumatic-artificial-muscle joint (AFSMC, SMC, PID)."""

__version__ = "0.1.0"
