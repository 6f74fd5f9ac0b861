# recorder: records topics to a rosbag2 bag (metadata.yaml + MCAP) that rosbag2, rosbags and Foxglove read.
# Use with:  ros2 run g2p_learner recorder --ros-args --params-file config/recorder.yaml -p output:=runs/bag1
#            (add -p use_sim_time:=true in simulation: log times are then sim times, as rosbag2's --use-sim-time)
# Every value here is the node's default; tests/test_bag_config.py keeps the two equal.
recorder:
  ros__parameters:
    output: ""                  # bag folder to create (must not exist); "" = rosbag2_YYYY_MM_DD-HH_MM_SS
    topics: [/quad/joint_states, /quad/tendon_state, /quad/activation, /quad/motor_command, /trajectory/cycle, /g2p/desired, /g2p/trial_result, /clock, /parameter_events]
    all_topics: false           # record every topic of the graph instead
    regex: ""                   # also record topics whose name matches
    exclude_regex: ""           # never record topics whose name matches
    storage: mcap               # only mcap
    compression: zstd           # MCAP chunk compression: zstd, lz4 or none
    chunk_size: 786432          # bytes of messages per chunk (rosbag2's MCAP default)
    flush_period: 1.0           # wall s after which a chunk is written however small: what kill -9 can lose
    queue_depth: 10000          # history depth of each subscription: messages DDS holds while the recorder is busy
    max_queue: 100000           # messages waiting for the disk before new ones are dropped (and counted)
    discovery_period: 0.1       # s between polls of the graph for new topics
    status_period: 10.0         # s between status lines in the log (0: none)
