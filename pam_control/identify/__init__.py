"""Identification of the PAM joint through the graph: experiment, analysis, report (no rclpy).

* :mod:`~pam_control.identify.design`: the experiment (operating point, PRBS excitation with
  an amplitude designed for an angle envelope, settle / excite / ramp-out phases) as a pure
  state machine the ``identify`` node steps once per sample;
* :mod:`~pam_control.identify.analysis`: data checks, ARX(na, nb, nk) selection on held-out
  data, the controller's structured model (Table 1 form behind a regulator dead time and
  lag), intervals, zeros, whiteness;
* :mod:`~pam_control.identify.report`: the ROS parameter file for ``afsmc_controller``, the
  Markdown report and its figures;
* :mod:`~pam_control.identify.session`: one run on the graph (start-up and sample-gap
  supervision, the applied setpoints, status, analysis) as the node feeds it;
* :mod:`~pam_control.identify.params`: the node's parameter table and the configurations it
  makes; :mod:`~pam_control.identify.cli`: the command line and ``identify --offline``;
* :mod:`~pam_control.identify.offline`: the experiment on the rig model in simulated time.

The node is :mod:`pam_control.nodes.identify`; the design rationale is in
``msg_docs/identify.md``.
"""
