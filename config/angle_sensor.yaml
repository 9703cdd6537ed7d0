# angle_sensor (msg_docs/angle_sensor.md): 200 Hz SYNC + ADC TPDO over CAN -> joint_states.
# ROS 2 params file; every default here equals the code default (test_node_angle_sensor checks).
/**:
  ros__parameters:
    autostart: true               # read-only; false when a lifecycle manager drives transitions
    sample_period: 0.005          # [s] read-only; the loop's sampling clock (steady timer)
    sample_timeout: 0.002         # [s] longest wait for the ADC answer to a SYNC
    # calibration.*: in the joint description, config/joint.yaml
    velocity_cutoff: 10.0         # low-pass of the backward difference [Hz] (JointState.velocity)
    max_consecutive_misses: 3     # missed samples in a row before ERROR (one miss: WARN)
    heartbeat_timeout: 0.35       # [s] ADC module heartbeat consumer time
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
    # CANopen: SDO configuration of the module on configure, read-only (msg_docs/angle_sensor.md,
    # msg_docs/can_protocol.md "SDO and the object dictionary")
    canopen:
      configure: true             # verify identity; write heartbeat time, TPDO
      eds_file: ""                # EDS/DCF of the module; "" = config/eds/pam_adc_module.eds
      vendor_id: 5259597          # 0x0050414D (the emulated modules); 0 = any
      product_code: 1026          # 0x402; 0 = any
      sdo_timeout: 0.3            # [s] SDO answer timeout (each request sent at most twice)
