# afsmc_controller parameters (ROS 2 params file; defaults = the code's, see msg_docs/afsmc_controller.md).
# Topics are SI (rad, Pa); the gains and the model are in the model units of Table 1 (deg, kPa).
/**:
  ros__parameters:
    mode: afsmc                  # afsmc | smc | pid, runtime switch (bumpless)
    model:
      a: [-1.9345, 0.9765]       # ARX a1, a2 (Eq. 9, Table 1) [-]
      b: [0.0126, 0.0124]        # ARX b1, b2 (Eq. 9, Table 1) [deg/kPa]
    afsmc:
      k_sw: 0.5                  # reaching-law gain K_sw (Table 2) [-]
      alpha: 0.1                 # sliding surface, 0 < alpha < 1 (Table 2) [-]
      phi: 0.04                  # adaptation rate (Table 2) [-]
      update_weights: previous   # Eq. 21 on W(s_k-1) (Eq. 36 holds); current = as printed
    smc:
      k_sw: 0.5                  # [-]
      alpha: 0.1                 # [-]
    pid:
      kp: 2.0                    # [kPa/deg]
      ki: 20.0                   # [kPa/(deg s)]
      kd: 0.06                   # [kPa s/deg]
      derivative_tau: 0.01       # [s]
    u_limit: 200000.0            # |dP| limit [Pa] (P0)
    sample_period: 0.005         # [s], read-only
    joint_name: pam_joint        # read-only
    joint_limit: 1.0             # protective stop beyond |theta| [rad]
    tracking_error_limit: 0.35   # protective stop beyond |y* - y| (20 deg) [rad]
    saturation_stop: 1.0         # protective stop after this long at the u_limit [s]; 0 = off
    resync_tolerance: 0.0005     # off-grid samples (|gap - T| > this) are put back on the grid [s]
    max_sample_gap: 0.0075       # gaps above this count floor(gap/T - 0.5) missed samples [s]
    restart_gap: 0.02            # gaps above this reset the controller [s]
    latency_warn: 0.0005         # WARN when p99 sample->command latency exceeds this [s]
    stats_window: 2000           # samples in the latency/cost statistics, read-only
