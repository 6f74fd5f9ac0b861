# Lifelong adaptation (scripts/run_adaptation.sh): after the paper's experiment, the plant is
# changed mid-run with `ros2 param set` on the sim driver and refinement goes on; at the end
# the original plant is set again. The experiment's own settings come from experiment.yaml.
adaptation:
  # The plant change: sim_driver parameters of docs/interfaces.md, set at run time.
  # fl_m0 (fore-left hip extensor / knee flexor) at 60 % and fl_m2 (extensor of both) at 75 %
  # of their tension, every leg segment 30 % heavier, and 1.5 x the friction (joints, cables).
  # Weakened motors alone hardly change what the maps must learn: the tension controller still
  # reaches every tension the task asks for (the task needs at most ~20 % of a tendon's
  # capacity) and only its transients change (0.73 -> 0.72 deg right after such a change,
  # docs/results.md, "Learning"). Heavier legs and more friction change the torques the activations
  # must make.
  change:
    motor_strength: [0.6, 1.0, 0.75, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
    mass_scale: 1.3
    friction_scale: 1.5
  # The change must leave the task within reach: at every point of the task's cycle each
  # leg's joint torques (inverse dynamics at the changed plant plus Coulomb friction) must be
  # producible with every tendon at most this share of what its motor can give.
  max_load_share: 0.9
  # Trials on the changed plant: the first runs the maps from before the change, the k+1-th
  # the maps after k refinements on it, so 11 trials report the RMSE after 5 and after 10.
  changed_trials: 11
  restored_trials: 5     # trials on the original plant at the end (the check: their median, as before the change)
  # The pre-change RMSE is the median of this many trials before the change (one trial against
  # one trial is within the spread from trial to trial: 0.45-0.68 deg over trials 11-15).
  baseline_trials: 5
  recovery_ratio: 1.5    # goal: back within this factor of the pre-change RMSE ...
  recovery_within: 5     # ... within this many refinements on the changed plant
  forget_tolerance: 0.1  # goal: original plant afterwards no worse than before (+10 % noise)
  # Learner parameters for the whole run, passed as -p overrides. `conditions.enabled`: the learner's
  # library of maps, one per plant condition (g2p_learner/contexts.py): a trial that the maps
  # which ran it predict far worse than their own recent trials means the plant changed; a
  # stored condition is then tried for one trial and taken back if it runs the task about as
  # well as before, otherwise a new condition starts; training weighs the current condition's
  # trials fully and the other conditions' at conditions.share of that (docs/results.md,
  # "Learning", has the measurements against plain appending).
  learner:
    conditions.enabled: true
