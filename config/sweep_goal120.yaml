# The 120 s goal: a trot within 1 deg after at most 120 s of robot experience (babbling plus
# trials together), on every seed. Rows: ways to spend those 120 s, with the default preset.
#   ros2 run g2p_learner sweep config/sweep_goal120.yaml --out results/sweep_goal120
# The report's ablation table gives, per row, the robot time until a trial first falls below
# 1 deg (median over seeds; "-" when a seed never gets there within the curriculum).
name: goal120
seeds: {start: 1, stop: 11}
curriculum: {babble_s: 60, trials: 6, trial_s: 10}
task: {kind: trot}
axes:
  schedule:
    babble60-6x10: {curriculum: {babble_s: 60, trials: 6, trial_s: 10}}
    babble40-8x10: {curriculum: {babble_s: 40, trials: 8, trial_s: 10}}
    babble80-4x10: {curriculum: {babble_s: 80, trials: 4, trial_s: 10}}
    babble60-12x5: {curriculum: {babble_s: 60, trials: 12, trial_s: 5}}
    babble40-4x20: {curriculum: {babble_s: 40, trials: 4, trial_s: 20}}
report:
  by: [schedule]
  table: ablation
