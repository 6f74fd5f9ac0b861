# tension_controller: PI control of the 12 tendon tensions (activation -> amplifier volts).
# Use with:  ros2 run quad_hw_bridge tension_controller --ros-args --params-file config/tension_controller.yaml
# setpoint_n = pretension_n + activation * (max_tension_n - pretension_n);
# reference  = setpoint_n of response_delay_steps ago through a reference_lag_s first-order lag
#              (the tension the drive should read now); error = reference - measured tension;
# command_v  = feedforward_v_per_n * setpoint_n + kp * error + integral, clamped to
#              [feedforward_v_per_n * pretension_n, max_voltage_v] (tendons never slack).
tension_controller:
  ros__parameters:
    kp_v_per_n: 0.2
    ki_v_per_n_s: 25.0
    feedforward_v_per_n: 0.9615384615384616   # 1 / (0.2 A/V * 0.026 N m/A / 5 mm)
    pretension_n: 0.3
    max_tension_n: 10.0        # tension at activation 1.0
    min_voltage_v: -10.0       # amplifier input range
    max_voltage_v: 10.0
    slew_rate_v_per_s: 0.0     # 0 = no slew limit
    max_dt_s: 0.05             # longest control step integrated
    reference_lag_s: 0.01      # s, modelled drive lag (motor current lag + cable stretch)
    response_delay_steps: 1    # control steps from a command to its first measured effect (1 in lockstep)
    watchdog_timeout: 0.1      # s of node time (sim time under use_sim_time) without activations -> 0 V
    control_rate: 100.0        # Hz, expected activation rate
    report_period: 10.0        # s between counter reports (only when they changed)
