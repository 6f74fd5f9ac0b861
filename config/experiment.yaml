# The paper's in-air experiment in simulation, as scripts/run_experiment.sh runs it.
# Flags and environment variables of the script override these (see its --help).
experiment:
  babble_s: 300.0        # s of robot time of motor babbling (5 minutes)
  trials: 15             # refinement trials of the task, the maps retrained after each
  trial_s: 20.0          # s of robot time per trial
  seed: 1                # seed of the plant, the babbling and the maps
  task: trot             # trot | orbit (task parameters: config/trajectory_generator.yaml)
  preset: default        # the learner's preset: paper (the published G2P as written) | default
  clock_mode: lockstep   # lockstep (as fast as the graph answers) | realtime
  timeout_factor: 4.0    # wall s allowed per s of robot time before a phase counts as hung
