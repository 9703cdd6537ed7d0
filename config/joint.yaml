# The joint description: one file every node of the graph reads (bringup and the launch file
# pass it to each node after the node's own file). Names, limits and pressures in SI units
# (rad, Pa).
/**:
  ros__parameters:
    joint_name: pam_joint        # joint_states name, reference/trajectory joint (read-only)
    joint_limit: 1.0             # range of motion |theta| <= joint_limit [rad] (read-only)
    joint:                       # range of motion and speed of every reference (read-only;
      min_position: -0.8         # reference_generator) [rad], inside +-joint_limit
      max_position: 0.8          # [rad]
      max_velocity: 5.0          # [rad/s]
      p0: 200000.0               # [Pa] gauge, mean muscle pressure P0 of Eq. 1 (P1 = P0 + dP,
                                 # P2 = P0 - dP): valve_driver, afsmc_controller, identify
      ambient_pressure: 101325.0 # [Pa] absolute = gauge + this (pressure topics are absolute)
    calibration:                 # the potentiometer (angle_sensor; read-only while active):
      offset_counts: 2048.0      # [counts] reading at theta = 0;  theta = direction *
      rad_per_count: 0.0011504855909142309  # [rad]  (counts - offset_counts) * rad_per_count
      direction: 1               # +1 | -1 (dP > 0, P1 > P2, must turn theta positive)
      min_counts: 1              # [counts] plausible range: the rails mean an open/shorted wiper
      max_counts: 4094           # [counts]
