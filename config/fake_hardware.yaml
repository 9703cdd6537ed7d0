# fake_hardware (msg_docs/fake_hardware.md): simulated rig behind emulated CAN modules.
# ROS 2 params file; every default here equals the code default (test_node_fake_hardware checks).
/**:
  ros__parameters:
    preset: "paper"               # read-only; paper | paper_load | realistic | realistic_load
    rig_overrides: ""             # read-only; YAML/JSON mapping of RigParams fields (SI)
    seed: 0                       # read-only; noise seed
    initial_theta: 0.0            # [rad] read-only; start at rest here, P0/P0
    load_mass: -1.0               # [kg] runtime: sudden load (Fig. 9); -1 = the preset's load
    true_state_period: 0.005      # [s] read-only; ~/true_state period, 0 = off
    valve_fallback_ramp: 25000.0  # [Pa/s] read-only; emulated module's power-on fallback ramp (0x2001; the driver writes can.valve_fallback_ramp_pa_s)
    # CAN bus, read-only; must be identical in every CAN-side node on one bus
    # (msg_docs/can_protocol.md). interface: virtual | socketcan | pcan | kvaser | ...
    can:
      interface: "inproc"         # 'inproc'/'virtual' connect buses inside one process only
      channel: "pam0"             # can0 / vcan0 on SocketCAN
      bitrate: 0                  # [bit/s] 0 = driver default (SocketCAN: set with ip link)
      valve_node_id: 16           # 0x10
      adc_node_id: 32             # 0x20
      sync_id: 128                # 0x080
      sync_counter: true          # SYNC carries a counter that the ADC module echoes
      pressure_pa_per_count: 100.0  # [Pa/count] wire scaling of every pressure
      adc_bits: 12                # [bit]
      heartbeat_period_s: 0.1     # [s] modules' heartbeat producer time
      valve_p_min_pa: 0.0         # [Pa] valve module's own set-pressure range
      valve_p_max_pa: 600000.0    # [Pa]
      valve_safe_pa: 200000.0     # [Pa] module's own safe output (boot, NMT stop, RPDO timeout)
      valve_rpdo_timeout_s: 0.1   # [s] module's RPDO deadline
      valve_fallback_ramp_pa_s: 25000.0  # [Pa/s] module's fallback ramp to valve_safe_pa (0x2001; 0 = step)
