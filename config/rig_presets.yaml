# Presets of the simulated PAM joint rig (pam_control.rig.presets.load_preset).
#
# Every value is SI (m, kg, kg m^2, N, Pa, s, rad); a preset may name a `base` preset and
# list only what differs. Keys are the fields of pam_control.rig.physics.RigParams; the model,
# the source or reasoning for each value, and what each preset is for are documented in
# msg_docs/rig_model.md. `paper` repeats the RigParams defaults on purpose (a test checks it).

presets:
  paper:
    description: >-
      Table 1 plant: the rig linearised at P0 = 0.2 MPa has c1 = 1015.5 deg/(s^2 kPa),
      c2 = 4.756 1/s, c3 = 1706 1/s^2, i.e. the ARX(2,2) model of Table 1 at 5 ms. Ideal
      regulators (no lag, no dead time, no hysteresis), 0.05 deg of angle noise. For
      controller development and for reproducing the paper's no-load results.
    params:
      # Geometry and mechanics
      pulley_radius: 0.030          # r [m]
      inertia: 5.2755e-3            # J [kg m^2], derived: 2 K(P0) r^2 / c3
      muscle_length: 0.400          # nominal length [m] (paper)
      muscle_diameter: 0.023        # nominal diameter [m] (paper)
      max_contraction: 0.25         # DMSP-like maximum contraction ratio
      x0: 0.037665                  # contraction at theta = 0 [m], derived from c1 / c3
      # Reynolds model (Eq. 3): F = f0 + f1 P, K = k0 + k1 P, B = b0j + b1j P
      f0: 0.0                       # [N]
      f1: 2.5e-3                    # [N/Pa]: 1500 N at 0.6 MPa, 0 % contraction
      k0: 0.0                       # [N/m]
      k1: 0.025                     # [N/(m Pa)]: zero force at 25 % contraction
      b0_contract: 18.086           # [N s/m]  } derived: sum at P0 = c2 J / r^2,
      b1_contract: 0.0              # [N s/(m Pa)] } contract/extend ratio 1.85 (Serres 2009)
      b0_extend: 4.8958             # [N s/m]
      b1_extend: 2.4479e-5          # [N s/(m Pa)]
      p0: 200000.0                  # P0 [Pa]
      slack_muscles: true           # muscles only pull
      muscle_hysteresis: 0.0        # H1 [N/Pa], braid friction off
      muscle_hysteresis_length: 1.0e-3  # Dahl x_h [m]
      # End stops at +/- 60 deg
      theta_limit: 1.0471975511965976   # [rad] = 60 deg
      stop_stiffness: 2000.0        # [N m/rad]
      stop_damping: 5.0             # [N m s/rad]
      # Load (none): 5 kg point mass at L = r on a horizontal arm when attached
      load_mass: 0.0                # [kg]
      load_arm: 0.030               # L [m]
      load_arm_angle: 1.5707963267948966  # [rad] = 90 deg: arm horizontal at theta = 0
      gravity: 9.81                 # [m/s^2]
      # Pressure regulators (SMC ITV-2030): ideal
      valve_tau: 0.0                # first-order lag [s]
      valve_dead_time: 0.0          # [s]
      valve_p_min: 5000.0           # [Pa] 0.005 MPa
      valve_p_max: 900000.0         # [Pa] 0.9 MPa
      valve_backlash: 0.0           # setpoint backlash width [Pa]
      pressure_sensor_noise: 0.0    # [Pa] standard deviation
      # Potentiometer + 12-bit ADC: 4096 counts over 270 deg, 2048 at theta = 0
      pot_range: 4.71238898038469   # [rad] = 270 deg
      adc_bits: 12
      adc_offset_counts: 2048
      adc_direction: 1
      adc_noise_counts: 0.76        # 0.05 deg / (270 deg / 4096)
      # Integrator
      max_substep: 1.0e-3           # [s]

  paper_load:
    base: paper
    description: >-
      `paper` plus the paper's 5 kg load (a point mass 30 mm from the axis, arm horizontal at
      theta = 0: +4.5e-3 kg m^2 of inertia and a gravity torque of up to 1.47 N m, about
      9 deg of sag at dP = 0). For the loaded experiments (Figs. 6, 8) and, with
      RigModel.set_load, the sudden-load test of Fig. 9.
    params:
      load_mass: 5.0

  realistic:
    base: paper
    description: >-
      What a controller meets on a real rig: proportional regulators with a 30 ms
      first-order lag and 30 ms dead time, 4.5 kPa setpoint backlash (0.5 % F.S.), braid
      friction hysteresis in the muscles, noisier potentiometer (0.1 deg) and outlet pressure
      sensors (1 kPa). For robustness tests and for honest latency/lag budgets; Table 1 does
      not describe this plant.
    params:
      valve_tau: 0.030
      valve_dead_time: 0.030
      valve_backlash: 4500.0
      pressure_sensor_noise: 1000.0
      muscle_hysteresis: 4.0e-5
      adc_noise_counts: 1.5

  realistic_load:
    base: realistic
    description: >-
      `realistic` plus the 5 kg load of `paper_load`.
    params:
      load_mass: 5.0

  slow:
    base: paper
    description: >-
      A third rig that no controller default was chosen on (issue 9): slower proportional
      regulators (70 ms first-order lag, 15 ms dead time), muscles with 30 % more force gain
      than Table 1's (c1 = 1320 deg/(s^2 kPa) instead of 1015.5, same stiffness c3, so the DC
      gain is 0.774 deg/kPa), more braid friction than `realistic` (H1 = 6e-5 N/Pa), 3 kPa
      setpoint backlash, 1 kPa pressure sensor noise and 0.07 deg of angle noise. For proving
      that identification and the rig-matched law are not tuned to `paper` and `realistic`.
    params:
      f1: 2.9675e-3                 # [N/Pa]: (F1 - K1 x0) 30 % above `paper` (c1 x 1.30)
      valve_tau: 0.070
      valve_dead_time: 0.015
      valve_backlash: 3000.0
      pressure_sensor_noise: 1000.0
      muscle_hysteresis: 6.0e-5
      adc_noise_counts: 1.06

  slow_load:
    base: slow
    description: >-
      `slow` plus the 5 kg load of `paper_load`.
    params:
      load_mass: 5.0
