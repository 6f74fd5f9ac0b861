# hw_bridge: the ROS side of the robot link (wall time, no use_sim_time).
#   ros2 run quad_hw_bridge hw_bridge --ros-args --params-file config/hw_bridge.yaml
# The calibration must equal the DAQ side's (config/daq_*.yaml); the bridge reports a mismatch.
hw_bridge:
  ros__parameters:
    state_endpoint: tcp://127.0.0.1:5555
    command_endpoint: tcp://127.0.0.1:5556
    control_rate: 100.0
    counts_per_rev: 8192
    zero_offset_counts: [0, 0, 0, 0, 0, 0, 0, 0]
    direction: [1, 1, 1, 1, 1, 1, 1, 1]
    velocity_cutoff_hz: 20.0
    max_voltage: 10.0
    slew_rate: 2000.0
    silence_timeout: 0.2
    reconnect_after: 2.0
    request_timeout: 1.0
    diagnostics_period: 1.0
    # Real time of the link thread (refusals are logged and counted in /diagnostics rt_refused).
    rt_priority: 70            # SCHED_FIFO 1-99 (needs root or CAP_SYS_NICE); 0 = off
    rt_cpu: -1                 # pin the link thread to this CPU; -1 = any
    gc_freeze: true            # no automatic gc; the link thread collects young objects between frames
    gil_switch_interval: 0.0005  # s a thread may hold the GIL while the link thread waits for it
    curve_enabled: false
    curve_client_secret_file: ""
    curve_server_public_file: ""
