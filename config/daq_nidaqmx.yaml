# daq_server on the DAQ computer with NI-DAQmx hardware. Edit the channel names to what
# NI MAX shows for your devices. Start it with the legs hanging straight down (incremental
# encoders count from zero at start).
#   python -m quad_hw_bridge.daq_server_node --params-file config/daq_nidaqmx.yaml     (no ROS)
#   ros2 run quad_hw_bridge daq_server --ros-args --params-file config/daq_nidaqmx.yaml
# The learning computer reaches this machine over the direct cable: bind to that
# interface's address (and set hw_bridge's endpoints to it), e.g. tcp://192.168.50.1:5555.
daq_server:
  ros__parameters:
    backend: nidaqmx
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
    counts_per_rev: 8192
    zero_offset_counts: [0, 0, 0, 0, 0, 0, 0, 0]
    direction: [1, 1, 1, 1, 1, 1, 1, 1]
    joint_range_low: [-1.05, -0.2, -1.05, -0.2, -1.05, -0.2, -1.05, -0.2]
    joint_range_high: [1.05, 1.95, 1.05, 1.95, 1.05, 1.95, 1.05, 1.95]
    # CURVE: set curve_enabled true on a link that is not a private cable.
    curve_enabled: false
    curve_server_secret_file: ""
    curve_clients_dir: ""
    # Encoders: one counter per joint (fl_hip, fl_knee, fr_hip, fr_knee, hl_hip, hl_knee, hr_hip, hr_knee).
    ni_encoder_counters: [Dev1/ctr0, Dev1/ctr1, Dev1/ctr2, Dev1/ctr3, Dev2/ctr0, Dev2/ctr1, Dev2/ctr2, Dev2/ctr3]
    ni_encoder_pulses_per_rev: 2048
    ni_encoder_decoding: X4
    # Amplifier inputs, one AO per motor (fl_m0, fl_m1, fl_m2, fr_m0, ... hr_m2).
    ni_ao_channels: [Dev3/ao0, Dev3/ao1, Dev3/ao2, Dev3/ao3, Dev3/ao4, Dev3/ao5,
                     Dev3/ao6, Dev3/ao7, Dev3/ao8, Dev3/ao9, Dev3/ao10, Dev3/ao11]
    # Tendon tension sensors (or the amplifiers' current monitors: analog_kind current, gain in A/V).
    analog_kind: tension
    ni_ai_channels: [Dev4/ai0, Dev4/ai1, Dev4/ai2, Dev4/ai3, Dev4/ai4, Dev4/ai5,
                     Dev4/ai6, Dev4/ai7, Dev4/ai8, Dev4/ai9, Dev4/ai10, Dev4/ai11]
    ni_ai_terminal: DIFF
    ni_ai_min_v: -10.0
    ni_ai_max_v: 10.0
    ni_ai_gain: [2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0]
    ni_ai_offset_v: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    ni_ai_sample_rate: 1000.0
    ni_read_timeout: 0.005
    ni_hw_watchdog_timeout: 0.2
    latency: 0.0
    jitter: 0.0
    loss: 0.0
