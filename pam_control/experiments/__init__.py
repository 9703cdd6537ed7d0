"""The paper's experiments (Tables 3-4, Fig. 9): scenario matrix, offline runner, reports.

``scenarios`` (pure data), ``offline`` (simulated time) and ``report`` never import rclpy;
graph mode lives in ``pam_control.experiments.graph`` and is imported only when asked for.
"""

from __future__ import annotations
