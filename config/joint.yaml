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
