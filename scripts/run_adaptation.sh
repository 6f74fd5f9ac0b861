#!/usr/bin/env bash
# Lifelong adaptation, the paper's open question, in simulation: the paper's experiment
# (babbling, then refinement trials), then the plant is changed mid-run through the sim
# driver's parameters (config/experiment_adaptation.yaml: weakened motors,
# heavier legs, more friction; checked first to leave the task within reach of the weakened
# motors) and refinement goes on; at the end the original plant is set again and refined on.
#
#   scripts/run_adaptation.sh                         # 5 min babbling, 15 + 11 + 3 trials of 20 s
#   scripts/run_adaptation.sh --babble-s 5 --trials 2 --changed-trials 2 --restored-trials 1 --trial-s 4
#
# The results folder holds what scripts/run_experiment.sh writes, plus adaptation.csv (RMSE
# before the change, right after, after 5 and 10 more refinements, on the original plant
# again), fig_adaptation_foot_paths.png, reach.txt (the reach check) and verdict.txt (the goals:
# back within 1.5 x the pre-change RMSE within 5 refinements; no worse on the original plant;
# the pre-change RMSE is the median of the last 5 trials before the change, the original
# plant's the median of its trials at the end).
set -euo pipefail
REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
G2P_COMMAND_LINE="$0 $*"
# shellcheck source=lib/common.sh
source "$REPO/scripts/lib/common.sh"
# shellcheck source=lib/experiment.sh
source "$REPO/scripts/lib/experiment.sh"

g2p_exp_parse_args "$@"
if [ "${G2P_OPT_HELP:-0}" = 1 ]; then
  cat <<EOT
Usage: scripts/run_adaptation.sh [OPTIONS]

Lifelong adaptation in simulation: the paper's experiment (babbling, then refinement trials),
then the plant is changed mid-run on the sim driver (config/experiment_adaptation.yaml:
weakened motors, heavier legs, more friction; checked first to leave the task within reach)
and refinement goes on; at the end the original plant is set again and refined on.

Examples:
  scripts/run_adaptation.sh                         # 5 min babbling, then the trials of the settings file
  scripts/run_adaptation.sh --babble-s 5 --trials 2 --changed-trials 2 --restored-trials 1 --trial-s 4

EOT
  g2p_exp_usage
  cat <<EOT
  --adaptation FILE  the plant change and goals (default config/experiment_adaptation.yaml)
  --changed-trials N refinements on the changed plant               (G2P_CHANGED_TRIALS)
  --restored-trials N trials on the original plant at the end       (G2P_RESTORED_TRIALS)

The results folder holds what scripts/run_experiment.sh writes, plus adaptation.csv (RMSE
before the change, right after, after more refinements, on the original plant again),
fig_adaptation_foot_paths.png, reach.txt (the reach check) and verdict.txt (the goals: back
within 1.5 x the pre-change RMSE within 5 refinements; no worse on the original plant).
EOT
  exit 0
fi
ADAPTATION=${G2P_ADAPTATION:-$G2P_CONFIG_DIR/experiment_adaptation.yaml}
AD_SETS=()
[ -z "${G2P_CHANGED_TRIALS:-}" ] || AD_SETS+=("--set=changed_trials=$G2P_CHANGED_TRIALS")
[ -z "${G2P_RESTORED_TRIALS:-}" ] || AD_SETS+=("--set=restored_trials=$G2P_RESTORED_TRIALS")
set -- "${G2P_EXTRA_ARGS[@]}"
while [ $# -gt 0 ]; do
  case $1 in
    --adaptation) [ $# -ge 2 ] || g2p_die "--adaptation needs a file"; ADAPTATION=$2; shift 2 ;;
    --changed-trials) [ $# -ge 2 ] || g2p_die "$1 needs a number"; AD_SETS+=("--set=changed_trials=$2"); shift 2 ;;
    --restored-trials) [ $# -ge 2 ] || g2p_die "$1 needs a number"; AD_SETS+=("--set=restored_trials=$2"); shift 2 ;;
    *) g2p_die "unknown argument $1 (see --help)" ;;
  esac
done
[ -f "$ADAPTATION" ] || g2p_die "no adaptation settings file $ADAPTATION"
ADAPTATION=$(cd "$(dirname "$ADAPTATION")" && pwd)/$(basename "$ADAPTATION")

g2p_exp_prepare "adaptation"
counts=$(python -m g2p_learner.experiment adaptation --adaptation "$ADAPTATION" "${AD_SETS[@]}") \
  || g2p_die "bad adaptation settings in $ADAPTATION (see above)"
eval "$counts"
cp "$ADAPTATION" "$G2P_OUT/adaptation.yaml"

# The change must leave the task within reach of the weakened motors: check before starting.
g2p_say "checking that the changed plant can still do the task"
reach_rc=0
python -m g2p_learner.experiment reach --adaptation "$ADAPTATION" --task "$G2P_TASK" \
  --trajectory-config "$G2P_CONFIG_DIR/trajectory_generator.yaml" \
  --tension-config "$G2P_CONFIG_DIR/tension_controller.yaml" >"$G2P_OUT/reach.txt" 2>&1 || reach_rc=$?
sed "s/^/$G2P_PREFIX   /" "$G2P_OUT/reach.txt" >&2
[ "$reach_rc" = 0 ] || g2p_die "the plant change in $ADAPTATION leaves the task out of reach (see above); choose a milder one"

mapfile -t change < <(python -m g2p_learner.experiment plant change --adaptation "$ADAPTATION")
mapfile -t restore < <(python -m g2p_learner.experiment plant restore --adaptation "$ADAPTATION" \
  --sim-config "$G2P_CONFIG_DIR/sim_driver.yaml")
if [ "${#change[@]}" -eq 0 ] || [ "${#restore[@]}" -ne "${#change[@]}" ]; then
  g2p_die "cannot read the plant change from $ADAPTATION"
fi
learner_lines=$(python -m g2p_learner.experiment learner --adaptation "$ADAPTATION") \
  || g2p_die "bad learner settings in $ADAPTATION"
learner_params=()
[ -z "$learner_lines" ] || mapfile -t learner_params <<<"$learner_lines"

G2P_TOTAL_TRIALS=$((G2P_TRIALS + G2P_CHANGED_TRIALS + G2P_RESTORED_TRIALS))
g2p_exp_start_graph "${learner_params[@]}"
g2p_exp_babble
g2p_exp_refine "$G2P_TRIALS" refine-original

g2p_say "changing the plant"
g2p_exp_set_plant plant-change "${change[@]}"
g2p_exp_refine "$G2P_CHANGED_TRIALS" refine-changed

g2p_say "setting the original plant again"
g2p_exp_set_plant plant-restore "${restore[@]}"
g2p_exp_refine "$G2P_RESTORED_TRIALS" refine-restored

g2p_exp_finish
[ -s "$G2P_OUT/adaptation.csv" ] || g2p_die "the report found no plant change in the bag (were /parameter_events recorded?)"
verdict_rc=0
python -m g2p_learner.experiment verdict "$G2P_OUT" --adaptation "$ADAPTATION" >"$G2P_OUT/verdict.txt" || verdict_rc=$?
[ "$verdict_rc" = 0 ] || [ "$verdict_rc" = 5 ] || g2p_die "could not judge the adaptation goals (see above)"
echo
echo "Adaptation (mean per-joint RMSE, deg):"
sed 's/^/  /' "$G2P_OUT/verdict.txt"
g2p_say "done: results in $G2P_OUT"
