# valve_driver (msg_docs/valve_driver.md): pressure_command (P1 absolute = ambient + P0 + dP)
# -> Eq. 1 -> valve RPDO over CAN. P0 and the ambient pressure: config/joint.yaml (joint.p0,
# joint.ambient_pressure; a 'p0' here is refused).
# ROS 2 params file; every default here equals the code default (test_node_valve_driver checks).
/**:
  ros__parameters:
    autostart: true               # read-only; false when a lifecycle manager drives transitions
    p_min: 0.0                    # [Pa] gauge, lowest set pressure of each regulator
    p_max: 400000.0               # [Pa] gauge, highest set pressure of each regulator
    # safety parameters (everything below but heartbeat_timeout/latency_window): they change
    # only while the node is unconfigured (msg_docs/valve_driver.md)
    max_command_age: 0.02         # [s] older commands are dropped (the watchdog handles silence)
    max_command_lead: 0.002       # [s] commands stamped further in the future: refused + stop
    command_timeout: 0.02         # [s] watchdog (4 periods): no accepted command -> hold
    watchdog_hold: 0.1            # [s] hold the applied command, then the controlled stop
    safe_state: "p0"              # p0 (both at P0: centred, stiff) | vent (both at p_min: limp)
    stop_max_speed: 30.0          # [deg/s] joint speed limit of a controlled stop
    stop_dc_gain: 0.595           # [deg/kPa] joint static gain (stop rate = max_speed/(gain*1.25))
    stop_blend_time: 0.15         # [s] S-curve blend (~ one natural period of the joint)
    resume_tolerance: 1000.0      # [Pa] after a stop: commands closer than this taken at once
    resume_rate: 25000.0          # [Pa/s] ... further ones approached by a slew at this rate
    shutdown_ramp_max: 5.0        # [s] longest blocking stop ramp at shutdown
    command_owner: ""             # node allowed to publish pressure_command ("" = first one)
    heartbeat_timeout: 0.35       # [s] read-only; valve module heartbeat consumer time
    latency_window: 12000         # read-only; latency samples kept (60 s at 200 Hz)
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
    # CANopen: SDO configuration of the module on configure, read-only (msg_docs/valve_driver.md,
    # msg_docs/can_protocol.md "SDO and the object dictionary")
    canopen:
      configure: true             # verify identity; write heartbeat, PDOs, RPDO deadline
      eds_file: ""                # EDS/DCF of the module; "" = config/eds/pam_valve_module.eds
      vendor_id: 5259597          # 0x0050414D (the emulated modules); 0 = any
      product_code: 1025          # 0x401; 0 = any
      sdo_timeout: 0.3            # [s] SDO answer timeout (each request sent at most twice)
