#!/usr/bin/env bash
# The paper's in-air experiment in simulation, end to end, as a user would run it:
# every node started with `ros2 run`, the learner driven through g2p_commander
# (babble, then refine), everything recorded to a bag by the recorder; then the report tool
# writes the summary and the figures from the bag alone.
#
#   scripts/run_experiment.sh                       # 5 min babbling, 15 trials of 20 s, trot, lockstep
#   scripts/run_experiment.sh --babble-s 5 --trials 2 --trial-s 4 --out /tmp/short
#
# The results folder holds bag/ (rosbag2, MCAP), maps/ (the learner's maps, data set and
# progress), summary.csv and summary.txt (per-joint RMSE in degrees after babbling and after
# each refinement), fig4_rmse_boxplot.png, fig5_joint_tracking.png, fig3_foot_paths.png,
# run.yaml (settings, commit, domain) and logs/ (one log per node and service call).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
G2P_COMMAND_LINE="$0 $*"
G2P_WALL_START=$(date +%s.%N)
# shellcheck source=lib/common.sh
source "$REPO/scripts/lib/common.sh"
# shellcheck source=lib/experiment.sh
source "$REPO/scripts/lib/experiment.sh"

g2p_exp_parse_args "$@"
if [ "${G2P_OPT_HELP:-0}" = 1 ]; then
  cat <<EOT
Usage: scripts/run_experiment.sh [OPTIONS]

Runs the paper's in-air experiment in simulation: starts sim_driver (lockstep), the tension
controller, the trajectory generator, the learner and the recorder; babbles, runs the
refinement trials, stops the graph and writes the report from the bag.

Examples:
  scripts/run_experiment.sh                       # 5 min babbling, 15 trials of 20 s, trot, lockstep
  scripts/run_experiment.sh --babble-s 5 --trials 2 --trial-s 4 --out /tmp/short

EOT
  g2p_exp_usage
  cat <<EOT

The results folder holds bag/ (rosbag2, MCAP), maps/, summary.csv and summary.txt (per-joint
RMSE in degrees after each trial), fig3_foot_paths.png, fig4_rmse_boxplot.png,
fig5_joint_tracking.png, run.yaml (settings, commit, domain) and logs/ (one log per node).
EOT
  exit 0
fi
[ "${#G2P_EXTRA_ARGS[@]}" -eq 0 ] || g2p_die "unknown argument(s): ${G2P_EXTRA_ARGS[*]} (see --help)"

g2p_exp_prepare "experiment"
G2P_TOTAL_TRIALS=$G2P_TRIALS
g2p_exp_start_graph
g2p_exp_babble
g2p_exp_refine "$G2P_TRIALS"
g2p_exp_finish
# Robot time against wall time, start-up and report included.
g2p_say "$(awk -v t0="$G2P_WALL_START" -v t1="$(date +%s.%N)" -v b="$G2P_BABBLE_S" -v n="$G2P_TRIALS" \
  -v s="$G2P_TRIAL_S" 'BEGIN { w = t1 - t0; r = b + n * s;
    printf "%g s of robot time (babbling and trials) in %d min %02d s of wall time, start-up and report included: %.1fx real time", r, int(w / 60), int(w) % 60, r / w }')"
g2p_say "done: results in $G2P_OUT"
