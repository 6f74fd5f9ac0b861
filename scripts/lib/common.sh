# shellcheck shell=bash
# Helpers shared by the experiment scripts (source it; bash only).
#
#   g2p_say / g2p_die          messages on stderr; g2p_die exits 1 after the cleanup trap runs
#   g2p_setup_traps            stop everything started here on exit, Ctrl-C (INT), TERM, HUP
#   g2p_pick_domain            a free ROS_DOMAIN_ID, held by a lock until every process here ends
#   g2p_new_results_dir DIR    a fresh results folder (never reuses one)
#   g2p_start NAME CMD...      start a process in its own process group, output to logs/NAME.log
#   g2p_stop NAME              SIGINT its group, wait, then TERM, then KILL
#   g2p_stop_all               stop every process started with g2p_start, newest first
#   g2p_wait_services S...     wait until `ros2 service list` shows every service S
#   g2p_call TIMEOUT_S OUT CMD...   run a command (e.g. a commander job) watching the nodes
#   g2p_check_alive            fail if a started process died
#
# Every started process gets its own process group (setsid), so stopping one stops its
# children too (`ros2 run` may run the node as a child), and a stray Ctrl-C at the terminal
# reaches only this script, which then stops the nodes in order (the recorder last, so the bag
# is closed properly). A reaper process outside the script's group stops the groups if the
# script itself is killed outright (kill -9).

G2P_NAMES=()
G2P_PGIDS=()
G2P_LOG_DIR=${G2P_LOG_DIR:-}
G2P_STOP_TIMEOUT_S=${G2P_STOP_TIMEOUT_S:-15}
G2P_PREFIX=${G2P_PREFIX:-[g2p]}
G2P_CLEANED=0
G2P_REAPER_PID=""

g2p_say() {
  if [ -t 2 ]; then printf '\r\033[K' >&2; fi
  printf '%s %s\n' "$G2P_PREFIX" "$*" >&2
}

g2p_die() {
  g2p_say "ERROR: $*"
  exit 1
}

# Print the last lines of a started process's log, to show why it failed.
g2p_show_log() {
  local name=$1 lines=${2:-25}
  local log="$G2P_LOG_DIR/$name.log"
  if [ -s "$log" ]; then
    printf '%s ----- last %s lines of %s -----\n' "$G2P_PREFIX" "$lines" "$log" >&2
    tail -n "$lines" "$log" >&2
    printf '%s -----\n' "$G2P_PREFIX" >&2
  fi
}

_g2p_index_of() {
  local name=$1 i
  for i in "${!G2P_NAMES[@]}"; do
    if [ "${G2P_NAMES[$i]}" = "$name" ]; then echo "$i"; return 0; fi
  done
  return 1
}

_g2p_group_alive() {
  # A group is alive while any process of it exists (kill -0 on the negative id).
  kill -0 -- "-$1" 2>/dev/null
}

# True while process PID exists and is not a zombie (one that ended, not yet waited for).
_g2p_running() {
  local stat
  stat=$(cat "/proc/$1/stat" 2>/dev/null) || return 1
  stat=${stat##*) }
  [ "${stat%% *}" != Z ]
}

# g2p_start NAME CMD...: start CMD in a new session/process group, stdout+stderr to the log.
g2p_start() {
  local name=$1; shift
  [ -n "$G2P_LOG_DIR" ] || g2p_die "internal: G2P_LOG_DIR is not set before g2p_start"
  mkdir -p "$G2P_LOG_DIR"
  # A background command of a non-interactive shell starts with SIGINT ignored, and a
  # program cannot tell; env restores the default so that SIGINT stops it as Ctrl-C would.
  setsid env --default-signal=INT,QUIT "$@" >"$G2P_LOG_DIR/$name.log" 2>&1 </dev/null &
  local pid=$!
  G2P_NAMES+=("$name")
  G2P_PGIDS+=("$pid")
  if [ -n "${G2P_REAPER_LIST:-}" ]; then echo "$pid" >>"$G2P_REAPER_LIST"; fi
}

# g2p_stop NAME: SIGINT the process group, wait; then SIGTERM; then SIGKILL.
g2p_stop() {
  local name=$1 i pgid t
  i=$(_g2p_index_of "$name") || return 0
  pgid=${G2P_PGIDS[$i]}
  [ -n "$pgid" ] || return 0
  # A stop right after the start can come before the process has made its own group (setsid):
  # its group does not exist yet, and it would go on to run while we wait for it. Let it get there.
  t=0
  while ! _g2p_group_alive "$pgid" && _g2p_running "$pgid" && [ "$t" -lt 40 ]; do sleep 0.05; t=$((t + 1)); done
  if ! _g2p_group_alive "$pgid" && _g2p_running "$pgid"; then
    kill -KILL "$pgid" 2>/dev/null || true  # still not in a group of its own after 2 s
  fi
  if _g2p_group_alive "$pgid"; then
    kill -INT -- "-$pgid" 2>/dev/null || true
    t=0
    while _g2p_group_alive "$pgid" && [ "$t" -lt $((G2P_STOP_TIMEOUT_S * 10)) ]; do sleep 0.1; t=$((t + 1)); done
    if _g2p_group_alive "$pgid"; then
      g2p_say "$name did not stop on SIGINT within ${G2P_STOP_TIMEOUT_S} s; sending SIGTERM"
      kill -TERM -- "-$pgid" 2>/dev/null || true
      t=0
      while _g2p_group_alive "$pgid" && [ "$t" -lt 50 ]; do sleep 0.1; t=$((t + 1)); done
    fi
    if _g2p_group_alive "$pgid"; then
      g2p_say "$name still running; killing it"
      kill -KILL -- "-$pgid" 2>/dev/null || true
    fi
  fi
  wait "$pgid" 2>/dev/null || true
  G2P_PGIDS[i]=""
}

g2p_stop_all() {
  local i
  for ((i = ${#G2P_NAMES[@]} - 1; i >= 0; i--)); do
    [ -n "${G2P_PGIDS[$i]}" ] && g2p_stop "${G2P_NAMES[$i]}"
  done
  return 0
}

# Exit status of a started process that has ended, or empty if it still runs.
g2p_exit_status() {
  local name=$1 i pgid
  i=$(_g2p_index_of "$name") || return 1
  pgid=${G2P_PGIDS[$i]}
  [ -n "$pgid" ] || return 1
  if kill -0 "$pgid" 2>/dev/null; then return 1; fi
  local rc=0
  wait "$pgid" 2>/dev/null || rc=$?
  echo "$rc"
}

# Fail (with the dead process's log) if any started process has ended.
g2p_check_alive() {
  local i pgid
  for i in "${!G2P_NAMES[@]}"; do
    pgid=${G2P_PGIDS[$i]}
    [ -n "$pgid" ] || continue
    if ! kill -0 "$pgid" 2>/dev/null; then
      local rc=0
      wait "$pgid" 2>/dev/null || rc=$?
      G2P_PGIDS[i]=""
      g2p_show_log "${G2P_NAMES[$i]}"
      g2p_die "${G2P_NAMES[$i]} stopped unexpectedly (exit status $rc); its log is $G2P_LOG_DIR/${G2P_NAMES[$i]}.log"
    fi
  done
}

_g2p_cleanup() {
  local rc=$?
  [ "$G2P_CLEANED" = 1 ] && return
  G2P_CLEANED=1
  trap - INT TERM HUP
  if [ "${#G2P_NAMES[@]}" -gt 0 ]; then
    g2p_stop_all
  fi
  if [ -n "$G2P_REAPER_PID" ]; then
    kill -TERM -- "-$G2P_REAPER_PID" 2>/dev/null || true
    wait "$G2P_REAPER_PID" 2>/dev/null || true
  fi
  if [ -n "${G2P_ON_EXIT:-}" ]; then "$G2P_ON_EXIT" "$rc" || true; fi
  return "$rc"
}

_g2p_on_signal() {
  local sig=$1
  g2p_say "caught SIG$sig: stopping every process this script started"
  _g2p_cleanup
  trap - EXIT
  case $sig in INT) exit 130 ;; TERM) exit 143 ;; *) exit 129 ;; esac
}

# g2p_setup_traps RUN_DIR: stop everything on exit and on INT/TERM/HUP; start the reaper.
g2p_setup_traps() {
  local run_dir=$1
  trap _g2p_cleanup EXIT
  trap '_g2p_on_signal INT' INT
  trap '_g2p_on_signal TERM' TERM
  trap '_g2p_on_signal HUP' HUP
  # The reaper: in its own session, so that it outlives a kill of this script's whole group;
  # it stops the listed process groups once this script is gone, then ends.
  G2P_REAPER_LIST="$run_dir/.pgids"
  : >"$G2P_REAPER_LIST"
  # shellcheck disable=SC2016  # expanded by the reaper's own shell
  setsid bash -c '
    parent=$1 list=$2
    trap "exit 0" TERM
    while kill -0 "$parent" 2>/dev/null; do sleep 0.5; done
    [ -f "$list" ] || exit 0
    while read -r g; do kill -INT -- "-$g" 2>/dev/null; done <"$list"
    sleep 5
    while read -r g; do kill -KILL -- "-$g" 2>/dev/null; done <"$list"
  ' g2p-reaper "$$" "$G2P_REAPER_LIST" >/dev/null 2>&1 </dev/null &
  G2P_REAPER_PID=$!
}

# g2p_pick_domain: export a ROS_DOMAIN_ID no other run of these scripts holds.
# G2P_DOMAIN_ID forces one (still locked, and refused if taken). The candidates avoid the
# ids the test suite picks (20..99) and stay in Linux's safe range (0..101) for Fast DDS.
g2p_pick_domain() {
  local dir=${G2P_LOCK_DIR:-${TMPDIR:-/tmp}/g2p-ros-domains}
  mkdir -p "$dir" || g2p_die "cannot create the lock folder $dir (set G2P_LOCK_DIR to a writable folder)"
  local candidates
  if [ -n "${G2P_DOMAIN_ID:-}" ]; then
    if ! [[ $G2P_DOMAIN_ID =~ ^[0-9]+$ ]] || [ "$G2P_DOMAIN_ID" -gt 232 ]; then
      g2p_die "G2P_DOMAIN_ID must be a ROS domain id 0..232, got '$G2P_DOMAIN_ID'"
    fi
    candidates=$G2P_DOMAIN_ID
  else
    candidates="${G2P_DOMAIN_IDS:-$(seq 1 19) 100 101}"
  fi
  local id fd
  for id in $candidates; do
    exec {fd}>"$dir/domain-$id.lock" || continue
    if flock -n "$fd"; then
      # The descriptor stays open (and inherited by every process started here), so the
      # lock holds until the last of them ends.
      export ROS_DOMAIN_ID=$id
      return 0
    fi
    exec {fd}>&-
  done
  if [ -n "${G2P_DOMAIN_ID:-}" ]; then
    g2p_die "ROS domain $G2P_DOMAIN_ID is in use by another run (lock $dir/domain-$G2P_DOMAIN_ID.lock); pick another G2P_DOMAIN_ID"
  fi
  g2p_die "every ROS domain id the scripts use ($candidates) is taken by other runs; wait for one to end or set G2P_DOMAIN_IDS"
}

# g2p_new_results_dir DIR: create DIR, or DIR-2, DIR-3... if it exists; print the one made.
g2p_new_results_dir() {
  local base=$1 dir=$1 n=1
  mkdir -p "$(dirname "$base")" || g2p_die "cannot create $(dirname "$base")"
  until mkdir "$dir" 2>/dev/null; do
    n=$((n + 1))
    [ "$n" -lt 100 ] || g2p_die "cannot create a results folder at $base (exists, or not writable)"
    dir="$base-$n"
  done
  echo "$dir"
}

# g2p_wait_services TIMEOUT_S SERVICE...: poll `ros2 service list` until all are there.
g2p_wait_services() {
  local timeout_s=$1; shift
  local start=$SECONDS missing listing s
  while :; do
    g2p_check_alive
    listing=$(ros2 service list 2>/dev/null || true)
    missing=()
    for s in "$@"; do
      grep -qx -- "$s" <<<"$listing" || missing+=("$s")
    done
    [ "${#missing[@]}" -eq 0 ] && return 0
    if [ $((SECONDS - start)) -ge "$timeout_s" ]; then
      g2p_die "services ${missing[*]} did not appear within $timeout_s s (ROS_DOMAIN_ID=$ROS_DOMAIN_ID); see the logs in $G2P_LOG_DIR"
    fi
    sleep 1
  done
}

# g2p_call TIMEOUT_S OUTFILE CMD...: run CMD in the background (output to OUTFILE), failing
# if it outlasts TIMEOUT_S wall seconds or any started node dies meanwhile. Returns CMD's status.
g2p_call() {
  local timeout_s=$1 out=$2; shift 2
  "$@" >"$out" 2>&1 </dev/null &
  local pid=$! start=$SECONDS
  while kill -0 "$pid" 2>/dev/null; do
    if ! (g2p_check_alive) 2>/dev/null; then
      kill -TERM "$pid" 2>/dev/null || true
      wait "$pid" 2>/dev/null || true
      g2p_check_alive  # says which node died, with its log, and exits
    fi
    if [ $((SECONDS - start)) -ge "$timeout_s" ]; then
      kill -TERM "$pid" 2>/dev/null || true
      wait "$pid" 2>/dev/null || true
      g2p_die "'$*' did not finish within $timeout_s s of wall time; raise G2P_TIMEOUT_FACTOR if the machine is slow (logs: $G2P_LOG_DIR)"
    fi
    sleep 0.5
  done
  local rc=0
  wait "$pid" || rc=$?
  return "$rc"
}
