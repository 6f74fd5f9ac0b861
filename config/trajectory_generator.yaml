# trajectory_generator: the cyclic task the learner follows (angles in rad, positive = flexion).
# Use with:  ros2 run trajectory_gen trajectory_generator --ros-args --params-file config/trajectory_generator.yaml
trajectory_generator:
  ros__parameters:
    task: trot                 # trot | orbit
    period: 3.6                # s
    amplitude: [0.5, 0.5]      # [hip, knee] rad
    offset: [0.0, 0.8]         # [hip, knee] rad (centre of the motion)
    phase_lag: 1.5707963267948966  # rad, knee behind hip (pi/2)
    # orbit only: radius scales of 10 control points equally spaced in phase around the
    # ellipse (offset, amplitude); 1.0 everywhere approximates the trot.
    features: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    points_per_cycle: 360      # points published over one period (>= 200)
    hip_limits: [-0.9, 0.9]    # rad, the robot's hard stops; a task leaving them is refused
    knee_limits: [-0.05, 1.8]  # rad
