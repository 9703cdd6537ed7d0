# identify parameters (ROS 2 params file; defaults = the code's, see msg_docs/identify.md).
# Topics are SI (rad, Pa); the analysis works in Table 1's units (deg, kPa). All read-only:
# one run is one experiment.
/**:
  ros__parameters:
    sample_period: 0.005           # T of the angle sensor [s]
    experiment:
      operating_point: 0.0         # dP about which the joint is excited [Pa]
      amplitude: 0.0               # PRBS amplitude [Pa]; 0 = designed (prior + envelope, pilot)
      min_amplitude: 2000.0        # [Pa]
      max_amplitude: 30000.0       # [Pa]
      peak_fraction: 0.6           # share of the envelope room the predicted peak may use [-]
      envelope: 0.5236             # |theta| limit, leaving it ends the experiment [rad] (30 deg)
      prbs_order: 9                # PRBS register length
      prbs_hold: 2                 # samples per PRBS bit
      seed: 1                      # PRBS seed
      settle_time: 1.0             # rest at the operating point first [s]
      pilot_time: 3.0              # amplitude corrected from the measured peak after this [s]
      max_gap: 0.1                 # longer between two stamps (or back): excitation restarts [s]
      max_restarts: 1              # restarts allowed after a broken record (0-3)
      duration: 30.0               # excitation [s], at most 60
      ramp_time: 0.5               # dP ramps (start, end, abort) [s]
      prior_a: [-1.9345, 0.9765]   # prior ARX a for the amplitude design (Table 1) [-]
      prior_b: [0.0126, 0.0124]    # prior ARX b (Table 1) [deg/kPa]
      start_timeout: 15.0          # longest wait for the valve driver and samples [s]
    analysis:
      validation_fraction: 0.3     # held-out share of the excitation [-]
      min_validation_fit: 50.0     # least simulation fit on it for a model to be written [%]
      min_snr: 10.0                # least output std / noise at rest [-]
      max_dead_time: 0.06          # dead-time search range [s]
      max_lag: 0.2                 # lag search range [s]
      use_pressures: true          # regulators from valve/pressures when reported
    output:
      dir: out/identify            # report.md, figures, result.json, parameter file
      params_file: ''              # empty = <dir>/afsmc_controller_identified.yaml
