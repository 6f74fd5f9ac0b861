# The 60 s goal (trial 5 at most 1.5 deg after 60 s of babbling) over 10 seeds on two plants:
# 20 cells.   ros2 run g2p_learner sweep config/sweep_goal60.yaml --out results/sweep_goal60
name: goal60
seeds: {start: 1, stop: 11}
curriculum: {babble_s: 60, trials: 5, trial_s: 20}
task: {kind: trot}
axes:
  plant.mass_scale: [1.0, 1.3]
report:
  by: plant.mass_scale
  threshold: {trial: 5, rmse_deg: 1.5}
