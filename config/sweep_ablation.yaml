# The ablation: what each addition to the paper's G2P buys (g2p_learner/presets.py, COMPONENTS).
# Rows (the learner axis): the paper preset; the default preset; default minus each component on
# in it; paper plus each component. Conditions: the default plant, a heavier plant with more
# friction, 13 ms of command delay, the orbit task, and 60 s of babbling instead of 300 s.
# 27 rows x 5 conditions x 5 seeds = 675 cells of 600 s of robot time each (babble60: 360 s).
#   ros2 run g2p_learner sweep config/sweep_ablation.yaml --out results/ablation --address HEAD_IP:6379
#   python bench/bench_ablation.py --out results/ablation      # the same, or a part of it (--rows, ...)
# tests/test_sweep_ablation.py checks that the rows are exactly the ones presets.py defines.
name: ablation
seeds: {start: 1, stop: 6}
curriculum: {babble_s: 300, trials: 15, trial_s: 20}
axes:
  learner:
    paper: {preset: paper}
    default: {preset: default}
    default-wide_maps: {preset: default, hidden: 6, hidden_activation: linear}
    default-ensemble: {preset: default, ensemble: 1}
    default-training_schedule: {preset: default, min_steps_babble: 0, min_steps_refine: 0, max_steps_refine: 0,
                                learning_rate_refine: 0.0, babble_decay: 0.0}
    default-babble_weight: {preset: default, babble_weight: 1.0}
    default-limit_margin: {preset: default, limit_margin: 0.0}
    default-input_clipping: {preset: default, clip_inputs: false, clip_quantile: 0.0}
    default-measured_position: {preset: default, measured_position: false}
    default-integral_feedback: {preset: default, ki: 0.0}
    default-delay_estimation: {preset: default, delay_ticks: 0}
    default-recovery: {preset: default, recover: false}
    default-answer_shaping: {preset: default, monotone_steps: 0, cocontract: false}
    default-task_memory: {preset: default, task_memory_gain: 0.0}
    paper+wide_maps: {preset: paper, hidden: 32, hidden_activation: tanh}
    paper+ensemble: {preset: paper, ensemble: 5}
    paper+training_schedule: {preset: paper, min_steps_babble: 3000, min_steps_refine: 300, max_steps_refine: 600,
                              learning_rate_refine: 0.001, babble_decay: 2700.0}
    paper+babble_weight: {preset: paper, babble_weight: 0.1}
    paper+limit_margin: {preset: paper, limit_margin: 0.03}
    paper+input_clipping: {preset: paper, clip_inputs: true, clip_quantile: 0.01}
    paper+measured_position: {preset: paper, measured_position: true}
    paper+integral_feedback: {preset: paper, ki: 500.0}
    paper+delay_estimation: {preset: paper, delay_ticks: -1}
    paper+recovery: {preset: paper, recover: true}
    paper+answer_shaping: {preset: paper, monotone_steps: 8, cocontract: true}
    paper+task_memory: {preset: paper, task_memory_gain: 0.25}
    paper+condition_library: {preset: paper, contexts: true}
  condition:
    plant: {}
    heavy: {plant: {mass_scale: 1.3, friction_scale: 1.5}}
    delayed: {plant: {command_delay_s: 0.013}}
    orbit: {task: {kind: orbit}}
    babble60: {curriculum: {babble_s: 60}}
report:
  by: [learner, condition]    # rows by learner, one block per condition
  table: ablation
