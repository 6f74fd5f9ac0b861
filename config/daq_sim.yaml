# daq_server with the simulated plant behind the link (hardware-in-the-loop without hardware).
#   ros2 run quad_hw_bridge daq_server --ros-args --params-file config/daq_sim.yaml
#   python -m quad_hw_bridge.daq_server_node --params-file config/daq_sim.yaml      (no ROS)
# Every setting is described in quad_hw_bridge/README.md.
daq_server:
  ros__parameters:
    backend: sim
    state_endpoint: tcp://127.0.0.1:5555
    command_endpoint: tcp://127.0.0.1:5556
    control_rate: 100.0
    watchdog_timeout: 0.05
    max_voltage: 10.0
    slew_rate: 2000.0
    # Real time of the loop thread (refusals are logged and counted; the loop runs anyway).
    rt_priority: 80        # SCHED_FIFO 1-99 (needs root or CAP_SYS_NICE); 0 = off
    rt_cpu: -1             # pin the loop thread to this CPU; -1 = any
    lock_memory: false     # mlockall the process
    gc_freeze: true        # no automatic garbage collection in the loop; young objects collected in slack time
    busy_wait: 0.0003      # spin the last 0.3 ms before each tick (s); 0 = sleep only
    # Encoder calibration; hw_bridge must use the same values.
    counts_per_rev: 8192
    zero_offset_counts: [0, 0, 0, 0, 0, 0, 0, 0]
    direction: [1, 1, 1, 1, 1, 1, 1, 1]
    # Range trip: hard stops (hip +-0.9, knee -0.05..1.8 rad) plus 0.15 rad.
    joint_range_low: [-1.05, -0.2, -1.05, -0.2, -1.05, -0.2, -1.05, -0.2]
    joint_range_high: [1.05, 1.95, 1.05, 1.95, 1.05, 1.95, 1.05, 1.95]
    # Simulated plant and emulated network.
    seed: 0
    physics_dt: 0.001      # s (1 ms over the graph: docs/results.md, "Physics step over the graph")
    command_delay: 0.0
    mass_scale: 1.0
    damping_scale: 1.0
    friction_scale: 1.0
    motor_strength: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    latency: 0.0
    jitter: 0.0
    loss: 0.0
