# reference_generator parameters (ROS 2 params file; defaults = the code's, see
# msg_docs/reference_generator.md). Angles in rad, frequencies in Hz, times in s.
/**:
  ros__parameters:
    trajectory: mixed_sine       # sine | mixed_sine | step | ramp | chirp | constant
    amplitude: 0.3490658503988659  # 20 deg; mixed_sine: first component (second 0.64x) [rad]
    frequency: 0.5               # [Hz]
    offset: 0.0                  # [rad]; step/ramp initial, constant value
    phase: 0.0                   # [rad] (sine, chirp)
    frequency_end: 2.0           # chirp end frequency [Hz]
    chirp_duration: 10.0         # [s]
    step_time: 1.0               # [s]
    ramp_rate: 0.17453292519943295  # 10 deg/s [rad/s]
    ramp_start: 1.0              # [s]
    start_blend: 1.0             # blend from the held position on ~/start [s]; 0 = jump
    horizon: 0.5                 # window look-ahead [s]
    publish_rate: 5.0            # [Hz], read-only
    point_spacing: 0.025         # window point spacing [s], read-only (Hermite interpolation)
    sample_period: 0.005         # the loop's sample time [s], read-only
    autostart: true              # read-only
    reference:
      max_step: 0.0873           # largest change per sample_period [rad] (5 deg), read-only
      max_stamp_age: 1.0         # external trajectories stamped earlier are refused [s]; 0 = off
    joint_state_timeout: 0.1     # older joint_states are not "the current angle" [s]
    tolerance:                   # external trajectories (0 = unchecked)
      path: 0.1745               # |theta - theta*| while running [rad] (10 deg)
      goal: 0.0175               # |theta - theta_end| at the goal [rad] (1 deg)
      stopped_velocity: 0.05     # |dtheta/dt| at the goal [rad/s]
      goal_time: 1.0             # time after the end to reach the goal [s]; 0 = no limit
