# visualizer: the robot on /quad/markers (visualization_msgs/MarkerArray) for Foxglove and RViz.
# Use with:  ros2 run g2p_learner visualizer --ros-args --params-file config/visualizer.yaml
# Every value here is the node's default (the simulated model's geometry); tests/test_visualizer.py
# keeps the two equal. For the real robot, give its measured hip positions and segment lengths.
visualizer:
  ros__parameters:
    rate_hz: 30.0              # marker messages per second of robot time (joint state stamps)
    frame_id: quad             # the fixed frame of every marker (set it as the viewer's fixed frame)
    trail_s: 0.0               # s the foot paths reach back; 0 = the task's period (/trajectory/cycle)
    path_every: 15             # the foot paths go in every 15th message (2 per s of robot time)
    path_points: 90            # at most this many points per foot path
    max_tension_n: 4.0         # N drawn red (trot trials: median 1.2 N, 99% below 2.6 N); 0 N is blue
    hip_positions_m: [0.09, 0.075, 0.35, 0.09, -0.075, 0.35, -0.09, 0.075, 0.35, -0.09, -0.075, 0.35]  # x, y, z per leg: fl, fr, hl, hr
    thigh_length_m: 0.1        # hip to knee
    shank_length_m: 0.11       # knee to foot
