# learner: G2P babbling, per-leg inverse maps and refinement trials (g2p_learner).
# Use with:  ros2 run g2p_learner learner --ros-args --params-file config/learner.yaml -p use_sim_time:=true
# Written by `python -m g2p_learner.config_yaml` from the defaults (g2p_learner/README.md has
# every parameter); settings marked (run time) may be changed with
# ros2 param set /learner NAME VALUE and apply from the next babbling run or trial.
learner:
  ros__parameters:
    preset: "default"  # paper: the seed paper's G2P as written (g2p_learner.presets); default: what measures best; settings given explicitly override it
    seed: 0  # seed of babbling, weight init and batch order
    trial_duration: 20.0  # default refinement trial length (s) (run time)
    control_rate: 100.0  # control tick rate of the driver (Hz)
    checkpoint_dir: ""  # checkpoint folder ('' = none)
    resume: false  # continue from the checkpoint in checkpoint_dir
    stall_timeout: 30.0  # wall s without a joint state before a running babble/refine call gives up (run time)
    pause_while_training: true  # pause the simulation (/quad/pause, where served) from a phase's last tick until the maps are trained (run time)
    # The groups below hold the `default` preset's values, commented out: `preset` decides
    # them unless a value is given. To set one, uncomment it with its group's line, or pass
    # -p GROUP.NAME:=VALUE (e.g. -p maps.hidden:=12).
    # babbling:  # motor babbling: random activations held for random times
    #   low: 0.0  # smallest babbling activation (run time)
    #   high: 0.2  # largest babbling activation (run time)
    #   scale: [1.0, 1.0, 1.0]  # per-tendon factor on the babbling range (m0, m1, m2 of each leg, or 12 values) (run time)
    #   hold: "uniform"  # hold distribution: uniform or exponential (run time)
    #   hold_min: 0.05  # shortest hold (s) (run time)
    #   hold_max: 0.5  # longest hold (s) (run time)
    #   hold_mean: 0.2  # mean hold, exponential (s) (run time)
    # data:  # the data set: pairing lag, kinematics estimation (Savitzky-Golay), sample weights
    #   lag_ticks: 2  # activation at tick i pairs with kinematics at i+lag
    #   limit_margin: 0.03  # samples with a joint this close (rad) to its babbling extremes are not trained on
    #   smooth_window: 9  # Savitzky-Golay window (ticks, odd)
    #   smooth_order: 3  # Savitzky-Golay polynomial order
    #   weighting: "uniform"  # sample weighting: uniform or recency (run time)
    #   weighting_half_life: 3.0  # recency half-life (segments) (run time)
    #   weighting_floor: 0.1  # recency weight floor (run time)
    #   babble_weight: 0.1  # weight of babbling samples relative to refinement samples (run time)
    # delay:  # command delay estimation from babbling (g2p_learner.delay)
    #   ticks: -1  # command delay beyond the reference plant's (ticks; -1 = estimated from each babbling run): the feedback gains slow with it
    # maps:  # the per-leg networks
    #   hidden: 32  # hidden neurons per network of a leg map
    #   ensemble: 5  # networks per leg map, each from its own initial weights and batch order; the map is their mean
    #   hidden_activation: "tanh"  # tanh, sigmoid or relu
    #   output_activation: "linear"  # linear (clipped) or sigmoid
    #   learning_rate: 0.003  # Adam step size
    #   batch_size: 512  # mini-batch size
    #   weight_decay: 0.0  # Adam weight decay
    #   clip_inputs: true  # clip map inputs to their babbling range
    #   clip_quantile: 0.01  # the clipping range spans these quantiles of the babbling inputs (0 = min..max)
    # training:  # how the maps are trained after babbling and after each trial
    #   learning_rate_refine: 0.001  # Adam step size of the retrainings after later trials (0 = learning_rate) (run time)
    #   learning_rate_refine_after: 5  # trials retrained at learning_rate before learning_rate_refine takes over (run time)
    #   epochs_babble: 60  # epochs of the first training
    #   min_steps_babble: 3000  # at least this many optimiser steps in a training after babbling (short babbling runs)
    #   epochs_refine: 5  # epochs of each retraining (run time)
    #   max_steps_refine: 600  # cap on steps per retraining (0 = none) (run time)
    #   min_steps_refine: 300  # at least this many optimiser steps per retraining, in whole epochs (short babbling runs; 0 = none) (run time)
    #   babble_prior: 0.0  # L2 prior on the weights in the training after babbling: Adam weight decay weight_decay + babble_prior / n over n pairs (1e-4 after 60 s of babbling, 2e-5 after 300 s; 0 = none); the retrainings after trials take weight_decay alone (run time)
    #   babble_decay: 2700.0  # decoupled (AdamW) weight decay in the training after babbling, min(babble_decay / n, 1) over n pairs: before every optimiser step the weights are scaled by 1 - learning_rate x that (0.45 after 60 s of babbling, 0.09 after 300 s; 0 = none); unlike babble_prior's decay it does not scale with the gradient; the retrainings after trials have none (run time)
    #   threads: 1  # torch threads for training
    #   threads_paused: 2  # torch threads for training while the learner has paused the simulation (pause_while_training with a driver serving /quad/pause): nothing else runs then; same weights, less time (run time)
    # feedback:  # position-error feedback through the maps in trials
    #   enabled: true  # position-error feedback in trials (run time)
    #   measured_position: true  # feedback: measured angles as the maps' position input (computed-torque style) (run time)
    #   kp: 400.0  # position error -> acceleration (1/s^2) (run time)
    #   kv: 40.0  # velocity error -> acceleration (1/s) (run time)
    #   ki: 500.0  # integral of position error -> acceleration (1/s^3) (run time)
    #   ki_after: 5  # ki acts only after this many trials of the session (while the maps are poor the integral winds legs into their stops) (run time)
    #   integral_limit: 0.05  # bound on the error integral (rad s) (run time)
    #   velocity_cutoff_hz: 20.0  # low-pass of the measured velocity (Hz) (run time)
    #   start_blend: 2.0  # blend from the starting pose into the task (s) (run time)
    #   end_blend: 2.0  # after a trial, blend to the task's centre pose over this long (s); held there between trials (run time)
    # recovery:  # stuck-leg recovery in trials
    #   enabled: true  # with feedback: a leg stuck far from its reference babbles free, then blends back into the task (run time)
    #   stuck_error: 0.3  # error that counts as stuck (rad) (run time)
    #   stuck_time: 0.5  # how long a leg is stuck before it recovers (s) (run time)
    #   max_s: 2.0  # longest babbling of one recovery (s) (run time)
    # shaping:  # answer shaping: monotone hold and nearest non-negative tensions
    #   monotone_steps: 8  # with feedback: steps along a large feedback demand at which the maps are evaluated; the answer is held where it stops growing (0 = off) (run time)
    #   monotone_above: 30.0  # feedback demand (rad/s^2, either joint of a leg) from which monotone_steps looks (run time)
    #   cocontract: true  # an answer with a negative tension is replaced by the non-negative one whose joint accelerations, in the maps' own view (their acceleration slopes), come closest (run time)
    #   cocontract_ridge: 0.0001  # cocontract: weight of the change in tensions against the change in accelerations (relative); larger stays nearer the maps' answer, very large is the clip (run time)
    # task_memory:  # trial-to-trial feedforward by phase of the cycle (g2p_learner.task_memory)
    #   gain: 0.25  # trial-to-trial memory of the task (g2p_learner.task_memory): share of a trial's feedback term, by phase of the cycle, added to the maps' acceleration input of the next trials (0 = off) (run time)
    #   after: 2  # task memory: used and learned only after this many trials (while the maps change fastest, in the first trials after babbling, it would count twice what they learn) (run time)
    #   lead: 2  # task memory: the feedback of tick i goes to the feedforward of tick i - lead (run time)
    #   leak: 0.0  # task memory: share of the feedforward forgotten at each update (0 = none) (run time)
    #   smooth: 0.05  # task memory: Gaussian smoothing over the phase (s) (run time)
    # conditions:  # the condition library: one set of maps per plant condition (g2p_learner.contexts)
    #   enabled: false  # lifelong learning with one set of maps per plant condition (g2p_learner.contexts) (run time)
    #   ratio: 5.0  # held-out loss over its usual, under the maps that ran a trial, that says the plant changed (run time)
    #   share: 0.3  # weight of other conditions' data as a share of the current one's (run time)
    #   share_trials: 5  # the current condition borrows context_share while it has at most this many trials, in proportion less beyond, and nothing beyond if it has babbling of its own (0 = always context_share) (run time)
    #   young_steps: 1500  # cap on optimiser steps per retraining while the current condition is young (a library of more than one condition, and at most context_share_trials trials of its own, none with that at 0; 0 = max_steps_refine) (run time)
    #   check_s: 6.0  # time into a trial (s) at which its first part is checked for a change; on one, a stored condition runs the rest of the trial (0 = only after each trial) (run time)
    #   max: 4  # most plant conditions kept (run time)
    #   memory: 3  # trials whose held-out loss (and RMSE) make a condition's usual (run time)
    #   rmse_ratio: 1.5  # a stored condition tried after a change is taken back within this times its usual RMSE (run time)
    #   keep_babble: false  # babbling keeps its weight in every condition (false: it belongs to the condition it was recorded in, and is part of the other conditions' share for the others) (run time)
    #   rmse_change: 3.0  # a trial run more than this times worse (RMSE) than its condition's usual says the plant changed at half context_ratio (0 = the held-out loss alone) (run time)
    #   learning_rate_after: 0  # with the condition library holding more than one condition: trials of the current condition retrained at learning_rate before learning_rate_refine takes over (run time)
