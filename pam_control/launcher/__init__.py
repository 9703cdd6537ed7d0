"""The graph launcher behind ``bringup`` and the experiments' graph mode.

* :mod:`~pam_control.launcher.config` — what one run does (:class:`RunConfig`) and the ROS
  arguments every node gets (parameter files and overrides through rcl, in both layouts);
* :mod:`~pam_control.launcher.graph` — the joint's graph in the composed or the processes
  layout on a caller-owned context (:class:`Graph`), stop signals, Trigger calls;
* :mod:`~pam_control.launcher.recorder` — the controller's state stream and the run summary;
* :mod:`~pam_control.launcher.figures` — CSV log, plot and the printed summary.
"""
