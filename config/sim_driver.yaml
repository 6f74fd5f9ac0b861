# sim_driver: the MuJoCo quadruped behind /quad/joint_states, /quad/tendon_state, /clock.
# Use with:  ros2 run quad_sim_driver sim_driver --ros-args --params-file config/sim_driver.yaml
# Plant changes (mass_scale, damping_scale, friction_scale, motor_strength, command_delay,
# angle_noise, tension_noise, true_velocity, watchdog_timeout, lockstep_timeout) may also be
# set at run time:  ros2 param set /sim_driver mass_scale 1.5
sim_driver:
  ros__parameters:
    seed: 0
    clock_mode: lockstep       # lockstep (as fast as the graph answers) | realtime (wall clock)
    control_rate: 100.0        # Hz of sim time: one joint state / tendon state / clock per tick
    physics_rate: 1000.0       # Hz of sim time, a whole multiple of control_rate (1 ms over the graph: docs/results.md, "Physics step over the graph")
    lockstep_timeout: 0.5      # wall s to wait for a tick's command before holding the last one
    watchdog_timeout: 0.1      # sim s without a good command -> all motors 0 V
    mass_scale: 1.0            # leg segment masses and inertias
    damping_scale: 1.0         # joint viscous damping
    friction_scale: 1.0        # joint and cable Coulomb friction
    motor_strength: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    command_delay: 0.003       # s from a motor command to the motors (the hardware link + DAQ)
    encoder_ppr: 2048          # pulses per revolution, x4 decoding
    angle_noise: 0.0           # rad, std, added before quantising
    tension_noise: 0.02        # N, std of the load cells (slack cables read 0 +- noise)
    true_velocity: false       # publish the causal estimate from the angles, as the hardware bridge
    velocity_cutoff: 20.0      # Hz, low-pass corner of that estimate
    initial_jitter: 0.01       # rad, std of the initial joint angles (from the seed)
    start_paused: false
    diagnostics_period: 1.0    # wall s between /diagnostics messages
