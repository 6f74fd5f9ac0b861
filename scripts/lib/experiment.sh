# shellcheck shell=bash
# The simulated experiment as a user would run it by hand, in functions shared by
# scripts/run_experiment.sh and scripts/run_adaptation.sh. Source after common.sh.
#
#   g2p_exp_usage                 the options both scripts take
#   g2p_exp_parse_args "$@"       options -> G2P_OPT_* (the rest in G2P_EXTRA_ARGS)
#   g2p_exp_prepare NAME          set-up, settings, results folder, logs, traps, ROS domain
#   g2p_exp_start_graph [-p ...]  recorder, sim_driver, tension_controller, trajectory_generator,
#                                 learner (extra words: learner parameter overrides), visualizer
#                                 (unless --no-markers), progress line
#   g2p_exp_babble                babbling for G2P_BABBLE_S s (through g2p_commander)
#   g2p_exp_refine N              N refinement trials of G2P_TRIAL_S s (through g2p_commander)
#   g2p_exp_set_plant TAG NAME<TAB>VALUE...   sim_driver plant parameters, one atomic change
#
# The learner's jobs and the plant changes go through `python -m g2p_commander` (the learner's
# actions, or its services where it has no actions): it exits non-zero with the node's own
# reason on a refusal, so nothing here reads CLI text.
#   g2p_exp_finish                stop the graph (recorder last), report, check the folder

G2P_REPO=${G2P_REPO:-$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)}
G2P_CONFIG_DIR=${G2P_CONFIG_DIR:-$G2P_REPO/config}
G2P_RECORD_TOPICS="/quad/joint_states,/quad/tendon_state,/quad/activation,/quad/motor_command,/trajectory/cycle,/g2p/desired,/g2p/trial_result,/clock,/parameter_events"

g2p_exp_usage() {
  cat <<EOF
Options (each also an environment variable; defaults from config/experiment.yaml):
  --babble-s S       seconds of motor babbling, robot time          (G2P_BABBLE_S)
  --trials N         refinement trials                              (G2P_TRIALS)
  --trial-s S        seconds per refinement trial, robot time       (G2P_TRIAL_S)
  --seed N           seed of the plant, babbling and maps           (G2P_SEED)
  --task KIND        trot or orbit                                  (G2P_TASK)
  --preset NAME      the learner's preset: paper or default         (G2P_PRESET)
  --realtime         run the simulation paced by the wall clock instead of lockstep
  --out DIR          results folder; must not exist or be empty     (G2P_OUT)
                     default: results/<UTC time stamp>/ in the repository
  --timeout-factor F wall seconds allowed per second of robot time  (G2P_TIMEOUT_FACTOR)
  --no-markers       do not run the visualizer nor record /quad/markers (G2P_MARKERS=false)
  --no-setup         do not run scripts/setup.sh first (the workspace must be built)
  G2P_LEARNER_PARAMS more learner parameters, NAME:=VALUE words ('maps.hidden:=16 ...')
  -h, --help         this text
Two runs at once do not disturb each other: each takes a free ROS_DOMAIN_ID (locked;
G2P_DOMAIN_ID forces one) and its own results folder. Ctrl-C stops every process started.
EOF
}

g2p_exp_parse_args() {
  G2P_OPT_SETUP=1
  G2P_SETS=()
  G2P_OUT=${G2P_OUT:-}
  G2P_EXTRA_ARGS=()
  local v
  # Environment variables first, flags override them.
  for v in BABBLE_S TRIALS TRIAL_S SEED TASK PRESET TIMEOUT_FACTOR CLOCK_MODE MARKERS; do
    local name="G2P_$v"
    if [ -n "${!name:-}" ]; then G2P_SETS+=("$(tr '[:upper:]' '[:lower:]' <<<"$v")=${!name}"); fi
  done
  while [ $# -gt 0 ]; do
    case $1 in
      --babble-s|--trials|--trial-s|--seed|--task|--preset|--timeout-factor)
        [ $# -ge 2 ] || g2p_die "$1 needs a value (see --help)"
        local key=${1#--}; key=${key//-/_}
        G2P_SETS+=("$key=$2"); shift 2 ;;
      --realtime) G2P_SETS+=("clock_mode=realtime"); shift ;;
      --no-markers) G2P_SETS+=("markers=false"); shift ;;
      --out) [ $# -ge 2 ] || g2p_die "--out needs a folder"; G2P_OUT=$2; shift 2 ;;
      --no-setup) G2P_OPT_SETUP=0; shift ;;
      -h|--help) G2P_OPT_HELP=1; shift ;;
      *) G2P_EXTRA_ARGS+=("$1"); shift ;;
    esac
  done
}

# g2p_exp_prepare RUN_KIND: everything before the nodes start.
g2p_exp_prepare() {
  local kind=$1
  if [ "$G2P_OPT_SETUP" = 1 ]; then
    g2p_say "setting up what is missing (scripts/setup.sh)"
    "$G2P_REPO/scripts/setup.sh" >&2 || g2p_die "scripts/setup.sh failed (see above); fix it, then run this again"
  fi
  set +u
  # shellcheck disable=SC1091
  source "$G2P_REPO/scripts/env.sh" || { set -u; g2p_die "cannot use the workspace: run scripts/setup.sh"; }
  set -u
  command -v ros2 >/dev/null || g2p_die "no ros2 command after sourcing scripts/env.sh; run scripts/setup.sh"

  local settings
  settings=$(python -m g2p_learner.experiment shell --config "$G2P_CONFIG_DIR/experiment.yaml" \
    "${G2P_SETS[@]/#/--set=}") || g2p_die "bad experiment settings (see above)"
  eval "$settings"

  if [ -n "$G2P_OUT" ]; then
    if [ -e "$G2P_OUT" ] && [ -n "$(ls -A "$G2P_OUT" 2>/dev/null)" ]; then
      g2p_die "results folder $G2P_OUT exists and is not empty; give a new one (nothing is overwritten)"
    fi
    mkdir -p "$G2P_OUT" || g2p_die "cannot create the results folder $G2P_OUT"
    G2P_OUT=$(cd "$G2P_OUT" && pwd)
  else
    G2P_OUT=$(g2p_new_results_dir "$G2P_REPO/results/$(date -u +%Y%m%dT%H%M%SZ)")
  fi
  G2P_LOG_DIR="$G2P_OUT/logs"
  mkdir -p "$G2P_LOG_DIR"
  g2p_setup_traps "$G2P_OUT"
  g2p_pick_domain
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  unset ROS_LOCALHOST_ONLY
  export PYTHONUNBUFFERED=1
  {
    echo "# $kind, started $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "command: $G2P_COMMAND_LINE"
    echo "git_commit: $(git -C "$G2P_REPO" rev-parse HEAD 2>/dev/null || echo unknown)"
    echo "ros_domain_id: $ROS_DOMAIN_ID"
    echo "ros2: $(command -v ros2)"
    printf '%s\n' "$settings" | sed 's/^G2P_\([A-Z_]*\)=/\L\1\E: /'
  } >"$G2P_OUT/run.yaml"
  g2p_say "$kind: ${G2P_BABBLE_S} s of babbling, ${G2P_TRIALS} refinement trials of ${G2P_TRIAL_S} s, task $G2P_TASK, preset $G2P_PRESET, $G2P_CLOCK_MODE, seed $G2P_SEED"
  g2p_say "results folder $G2P_OUT (ROS_DOMAIN_ID=$ROS_DOMAIN_ID; node logs in logs/)"
}

# Wall seconds allowed for SIM_S seconds of robot time plus fixed slack for start and training.
g2p_exp_timeout() {
  python - "$1" "$G2P_TIMEOUT_FACTOR" "$2" <<'EOF'
import math, sys
sim_s, factor, slack = (float(a) for a in sys.argv[1:4])
print(math.ceil(sim_s * factor + slack))
EOF
}

# --params-file config/NODE.yaml if that file exists (a node's defaults otherwise).
_g2p_params_file() {
  local f="$G2P_CONFIG_DIR/$1.yaml"
  if [ -f "$f" ]; then printf '%s\n' --params-file "$f"; fi
}

g2p_exp_start_graph() {
  local learner_overrides=("$@") extra=()
  # G2P_LEARNER_PARAMS: more learner parameters, NAME:=VALUE words (e.g. 'maps.ensemble:=1').
  read -r -a extra <<<"${G2P_LEARNER_PARAMS:-}"
  learner_overrides+=("${extra[@]}")
  local sim=(-p use_sim_time:=true)
  # The recorder first, so that it records the whole run from the first tick.
  local pf topics=$G2P_RECORD_TOPICS
  [ "$G2P_MARKERS" != True ] || topics+=",/quad/markers"
  mapfile -t pf < <(_g2p_params_file recorder)
  g2p_start recorder ros2 run g2p_learner recorder --ros-args "${pf[@]}" "${sim[@]}" \
    -p "output:=$G2P_OUT/bag" -p "topics:=[${topics//,/, }]"
  # The sim driver is the clock (it publishes /clock), so it alone runs on wall time.
  mapfile -t pf < <(_g2p_params_file sim_driver)
  g2p_start sim_driver ros2 run quad_sim_driver sim_driver --ros-args "${pf[@]}" \
    -p "seed:=$G2P_SEED" -p "clock_mode:=$G2P_CLOCK_MODE"
  mapfile -t pf < <(_g2p_params_file trajectory_generator)
  g2p_start trajectory_generator ros2 run trajectory_gen trajectory_generator --ros-args "${pf[@]}" "${sim[@]}" \
    -p "task:=$G2P_TASK"
  mapfile -t pf < <(_g2p_params_file tension_controller)
  g2p_start tension_controller ros2 run quad_hw_bridge tension_controller --ros-args "${pf[@]}" "${sim[@]}"
  local lp=()
  local o
  for o in "${learner_overrides[@]}"; do lp+=(-p "$o"); done
  mapfile -t pf < <(_g2p_params_file learner)
  g2p_start learner ros2 run g2p_learner learner --ros-args "${pf[@]}" "${sim[@]}" \
    -p "preset:=$G2P_PRESET" -p "seed:=$G2P_SEED" -p "trial_duration:=$G2P_TRIAL_S" \
    -p "checkpoint_dir:=$G2P_OUT/maps" "${lp[@]}"
  local started="recorder, sim_driver, trajectory_generator, tension_controller, learner"
  if [ "$G2P_MARKERS" = True ]; then
    mapfile -t pf < <(_g2p_params_file visualizer)
    g2p_start visualizer ros2 run g2p_learner visualizer --ros-args "${pf[@]}" "${sim[@]}"
    started+=", visualizer"
  fi
  g2p_say "started $started; waiting for their services"
  g2p_wait_services 120 /g2p/babble /g2p/refine /quad/reset
  # One progress line on this terminal while the run goes on.
  local plain=()
  [ -t 1 ] || plain=(--plain)
  setsid env --default-signal=INT,QUIT python -m g2p_learner.progress --trials "$G2P_TOTAL_TRIALS" --babble-s "$G2P_BABBLE_S" \
    --trial-s "$G2P_TRIAL_S" "${plain[@]}" </dev/null &
  G2P_NAMES+=(progress)
  G2P_PGIDS+=("$!")
  echo "$!" >>"$G2P_REAPER_LIST"
}

# g2p_exp_job TAG SIM_S ARGS...: one `python -m g2p_commander ARGS...` (SIM_S robot seconds of
# work), watched by g2p_call; fails loudly with the node's reason. Its output is logs/call-TAG.log.
g2p_exp_job() {
  local tag=$1 sim_s=$2; shift 2
  local out="$G2P_LOG_DIR/call-$tag.log" timeout_s rc=0
  timeout_s=$(g2p_exp_timeout "$sim_s" 300)
  g2p_call "$timeout_s" "$out" python -m g2p_commander "$@" || rc=$?
  if [ "$rc" != 0 ]; then
    cat "$out" >&2
    local why
    why=$(sed -n 's/^\[commander\] ERROR: //p' "$out" | tail -n 1)
    g2p_die "${why:-python -m g2p_commander $* failed (status $rc; output above, also in $out)}"
  fi
}

g2p_exp_babble() {
  g2p_say "babbling for $G2P_BABBLE_S s of robot time, then training the maps"
  g2p_exp_job babble "$G2P_BABBLE_S" babble "$G2P_BABBLE_S" --seed "$G2P_SEED"
  g2p_say "babbling done: $(tail -n 1 "$G2P_LOG_DIR/call-babble.log")"
}

# g2p_exp_refine N TAG: N refinement trials.
g2p_exp_refine() {
  local n=$1 tag=${2:-refine}
  local sim_s
  sim_s=$(python -c "print($n * $G2P_TRIAL_S)")
  g2p_say "refining: $n trial(s) of $G2P_TRIAL_S s"
  g2p_exp_job "$tag" "$sim_s" refine "$n" --trial-duration "$G2P_TRIAL_S"
}

# g2p_exp_set_plant TAG NAME<TAB>VALUE...: set sim_driver's plant parameters in one atomic change.
g2p_exp_set_plant() {
  local tag=$1 line assignments=()
  shift
  for line in "$@"; do assignments+=("${line%%$'\t'*}=${line#*$'\t'}"); done
  g2p_exp_job "$tag" 0 set-plant "${assignments[@]}"
  g2p_say "set /sim_driver ${assignments[*]}"
}

# Stop the graph (recorder last: it closes the bag), write the report, check the folder.
g2p_exp_finish() {
  local rc_name
  for rc_name in progress learner tension_controller trajectory_generator sim_driver visualizer recorder; do
    g2p_stop "$rc_name"
  done
  [ -f "$G2P_OUT/bag/metadata.yaml" ] || g2p_die "the recorder left no bag at $G2P_OUT/bag (log: $G2P_LOG_DIR/recorder.log)"
  [ -f "$G2P_OUT/maps/maps.pt" ] || g2p_die "the learner left no maps in $G2P_OUT/maps (log: $G2P_LOG_DIR/learner.log)"
  g2p_say "writing the report from the bag"
  local rc=0
  python -m g2p_learner.report "$G2P_OUT/bag" --out "$G2P_OUT" || rc=$?
  if [ "$rc" = 3 ]; then
    g2p_die "the bag does not hold every tick the learner scored (see above and $G2P_LOG_DIR/recorder.log); the summary and figures are written from what it holds"
  fi
  [ "$rc" = 0 ] || g2p_die "the report tool failed (status $rc; see above)"
  local f missing=()
  for f in bag/metadata.yaml maps/maps.pt summary.csv summary.txt fig3_foot_paths.png fig4_rmse_boxplot.png \
           fig5_joint_tracking.png; do
    [ -s "$G2P_OUT/$f" ] || missing+=("$f")
  done
  [ "${#missing[@]}" -eq 0 ] || g2p_die "the results folder lacks ${missing[*]}"
}
