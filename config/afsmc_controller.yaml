# afsmc_controller parameters (ROS 2 params file; defaults = the code's, see msg_docs/afsmc_controller.md).
# Topics are SI (rad, Pa); the gains and the model are in the model units of Table 1 (deg, kPa).
# joint_name and joint_limit come from config/joint.yaml (the joint description every node reads).
# Safety limits are read-only: they are set here or with -p at start, never loosened at run time.
# The identify tool writes model.a, model.b, model.dead_time and model.lag_tau for your rig.
/**:
  ros__parameters:
    mode: rh_afsmc                  # afsmc | smc | pid | afsmc_dc | smc_dc | rh_afsmc | rh_smc
    sample_timeout: 0.1             # [s]
    latency_warn: 0.002             # [s]
    stats_window: 2000              # read-only
    tracking_error_limit: 0.35      # [rad], read-only
    saturation_stop: 1.0            # [s], read-only
    stop_speed: 0.5                 # [rad/s], read-only
    max_joint_speed: 60.0           # [rad/s], read-only
    max_joint_accel: 8000.0         # [rad/s^2], read-only
    implausible_limit: 3            # read-only
    stuck_time: 0.25                # [s], read-only
    stuck_command_change: 15000.0   # [Pa], read-only
    reentry_blend: 0.5              # [s]
    resync_tolerance: 0.0005        # [s]
    max_sample_gap: 0.0075          # [s]
    restart_gap: 0.02               # [s]
    model:
      a: [-1.9345, 0.9765]
      b: [0.0126, 0.0124]           # [deg/kPa]
      dead_time: 0.0                # [s]
      lag_tau: 0.0                  # [s]
    u_limit: 200000.0               # [Pa]
    sample_period: 0.005            # [s], read-only
    afsmc:
      k_sw: 0.5
      alpha: 0.1
      phi: 0.04
      update_weights: previous      # current | previous
    smc:
      k_sw: 0.5
      alpha: 0.1
    pid:
      kp: 2.0                       # [kPa/deg]
      ki: 20.0                      # [kPa/(deg s)]
      kd: 0.06                      # [kPa s/deg]
      derivative_tau: 0.01          # [s]
    afsmc_dc:
      k_sw: 0.0
      alpha: 0.1
      preview: true
      phi: 0.04
    smc_dc:
      k_sw: 0.0
      alpha: 0.1
      preview: true
    rh_afsmc:
      horizon: 8                    # [samples]
      moves: 2                      # [samples]
      move_penalty: 10.0
      k_sw: 1.0
      alpha: 0.1
      phi: 0.04
      d_bound: 2.0                  # [deg]
      meas_noise: 0.05              # [deg]
      process_noise: 0.01           # [deg]
      disturbance_noise: 0.001      # [deg]
      leak: 5.0                     # [1/s]
      gain_memory: 0.0              # [s] experimental input-gain estimate (0: off; e.g. 2)
      gain_min: 0.4
      gain_max: 2.5
      gain_rate: 0.5                # [1/s]
    rh_smc:
      horizon: 8                    # [samples]
      moves: 2                      # [samples]
      move_penalty: 10.0
      k_sw: 1.0
      alpha: 0.1
      d_bound: 2.0                  # [deg]
      meas_noise: 0.05              # [deg]
      process_noise: 0.01           # [deg]
      disturbance_noise: 0.001      # [deg]
      leak: 5.0                     # [1/s]
