# Outcome of one refinement trial.
std_msgs/Header header
# Numbered on across calls: trial 1 runs the map trained on babbling alone, trial k the
# map retrained after trials 1..k-1.
uint32 trial
# Task kind, e.g. "trot" or "orbit".
string kind
builtin_interfaces/Time start
builtin_interfaces/Time end
# Per-joint RMSE (rad) of the joint angles over the last half of the trial, 8 values.
float64[] rmse
float64 rmse_mean
# Samples in the data set after this trial's data were appended.
uint32 dataset_size
# Training loss (mean squared error on scaled activations) after retraining.
float64 train_loss
float64 train_seconds
# Whether position-error feedback was on during the trial.
bool feedback
# Stuck-leg recoveries during the trial (a leg far from its reference for long enough babbles
# free, then blends back into the task) and the robot time legs spent babbling in them (s).
uint32 recoveries
float64 recovery_seconds
# With the learner's condition library (parameter contexts): the plant condition whose maps
# this trial's data went to and that run the next trial (0 without the library).
uint32 context
