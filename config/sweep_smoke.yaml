# A 4-cell smoke sweep (2 seeds x 2 plants, 10 s of babbling, 1 trial of 4 s): about a minute
# on 2 cores.   ros2 run g2p_learner sweep config/sweep_smoke.yaml --out /tmp/sweep_smoke
name: smoke
seeds: [1, 2]
curriculum: {babble_s: 10, trials: 1, trial_s: 4}
task: {kind: trot}
# A shorter first training than the learner's 3000 steps keeps the smoke quick.
learner: {min_steps_babble: 1000}
axes:
  plant.mass_scale: [1.0, 1.3]
report:
  by: plant.mass_scale
  threshold: {trial: 1, rmse_deg: 45}
