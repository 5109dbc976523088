#!/usr/bin/env bash
# The secure setup of deploy/README.md on one machine: a CA and a certificate per node,
# a TLS-only router with access control and logins, `uav sim` with two vehicles, vehicle
# agent 1 run directly and vehicle agent 2 under `uav run` (the Pi's supervisor) with a
# watcher, and the circle agent flying vehicle 1 — every process with its own identity.
#
#   deploy/local/secure-fleet.sh            # run until Ctrl-C
#   deploy/local/secure-fleet.sh --check    # start, prove it works and is locked, stop
#
# Environment: UAV (the uav command, default .venv/bin/uav), WORK (a directory for
# certificates and logs, default a new temporary one), PORT (router port, default 7447).
set -euo pipefail

UAV=${UAV:-.venv/bin/uav}
WORK=${WORK:-$(mktemp -d -t uav-secure-XXXXXX)}
PORT=${PORT:-7447}
EP="tls/127.0.0.1:$PORT"
CHECK=0
[[ "${1:-}" == "--check" ]] && CHECK=1
CERTS="$WORK/certs"
PIDS=()

cleanup() {  # Ctrl-C to each, newest first; what has not stopped 10 s later is killed
  local status=$? deadline=$((SECONDS + 10)) stuck=0
  for ((i = ${#PIDS[@]} - 1; i >= 0; i--)); do kill -INT "${PIDS[i]}" 2>/dev/null || true; done
  for pid in "${PIDS[@]}"; do
    while kill -0 "$pid" 2>/dev/null && ((SECONDS < deadline)); do sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then
      echo "secure-fleet: $(ps -o args= -p "$pid" | cut -c1-80) did not stop on SIGINT: killed" >&2
      kill -KILL "$pid" 2>/dev/null || true
      stuck=1
    fi
    wait "$pid" 2>/dev/null || true
  done
  ((stuck)) && exit 1
  exit "$status"
}
trap cleanup EXIT
trap 'exit 130' INT TERM

wait_for() {  # wait_for FILE REGEX [SECONDS]: until a line of FILE matches, or fail
  local deadline=$((SECONDS + ${3:-30}))
  until grep -Eq "$2" "$1" 2>/dev/null; do
    if ((SECONDS > deadline)); then
      echo "secure-fleet: timed out waiting for /$2/ in $1:" >&2; tail -20 "$1" >&2; exit 1
    fi
    sleep 0.2
  done
}

echo "== certificates in $CERTS"
certs() { "$UAV" certs --dir "$CERTS" --listen "$EP" "$@" >/dev/null; }
certs init --logins
certs issue vehicle-1 --role vehicle
certs issue vehicle-2 --role vehicle
certs issue circle-1 --role agent --vehicles 1 \
  --commands takeoff,set_speed,set_position,land,rtl,get_position,get_state,log
certs issue croprow-1 --role agent --vehicles 1
certs issue operator --role operator
certs issue viewer --role viewer
"$UAV" certs --dir "$CERTS" ls

echo "== router on $EP"
"$UAV" router --zenoh-config "$CERTS/secure.json5" --credentials "$CERTS/nodes/router" \
  >"$WORK/router.log" 2>&1 &
PIDS+=($!)
wait_for "$WORK/router.log" "listening on tls/"

echo "== uav sim --count 2"
"$UAV" sim --count 2 --base-port 0 --speedup 5 >"$WORK/sim.log" 2>&1 &
PIDS+=($!)
wait_for "$WORK/sim.log" "^ready"
mapfile -t AUTOPILOTS < <(sed -nE 's/^vehicle [0-9]+ sysid [0-9]+ (tcp:[^ ]+).*/\1/p' "$WORK/sim.log")

echo "== vehicle agent 1 (${AUTOPILOTS[0]})"
"$UAV" vehicle --id 1 --autopilot "${AUTOPILOTS[0]}" --connect "$EP" --no-multicast \
  --credentials "$CERTS/nodes/vehicle-1" >"$WORK/vehicle-1.log" 2>&1 &
PIDS+=($!)

echo "== uav run: vehicle agent 2 (${AUTOPILOTS[1]}) and a watcher, as on Pi 2"
cat >"$WORK/pi-2.toml" <<EOF
[session]
connect = ["$EP"]
[vehicle]
id = "2"
autopilot = "${AUTOPILOTS[1]}"
args = ["--no-multicast"]
credentials = "certs/nodes/vehicle-2"
[[agents]]
name = "watch"
command = ["uav", "ls", "--watch"]
credentials = "certs/nodes/viewer"
EOF
"$UAV" run --config "$WORK/pi-2.toml" >"$WORK/pi-2.log" 2>&1 &
PIDS+=($!)
wait_for "$WORK/vehicle-1.log" "vehicle 1 ready"
wait_for "$WORK/pi-2.log" "\[vehicle\] vehicle 2 ready"
wait_for "$WORK/pi-2.log" "\[watch\] \+ vehicle 2"

as() { local who=$1; shift; "$UAV" "$@" --connect "$EP" --credentials "$CERTS/nodes/$who"; }
echo "== who is online (as viewer)"
as viewer ls
echo "== the operator asks vehicle 1 where it is"
as operator send 1 get_position
echo "== croprow-1 may not arm: the router drops it, the vehicle never sees it"
if as croprow-1 send 1 arm --source croprow-1 --timeout 2; then
  echo "secure-fleet: croprow-1 armed vehicle 1: access control is not working" >&2; exit 1
fi
echo "== croprow-1 may not start a mission: only the operator may"
if as croprow-1 send 1 start_mission --source croprow-1 --timeout 2; then
  echo "secure-fleet: croprow-1 started a mission: access control is not working" >&2; exit 1
fi
echo "== a node without a certificate cannot connect"
if "$UAV" ls --connect "$EP" 2>/dev/null; then
  echo "secure-fleet: a node without a certificate connected" >&2; exit 1
fi
if ((CHECK)); then
  echo "secure-fleet: ok (logs and certificates in $WORK)"
  exit 0
fi

echo "== the circle agent waits for the operator's start, then flies vehicle 1 (logs in $WORK)"
as circle-1 agent circle --vehicle 1 --radius 5 --alt 5 >"$WORK/circle-1.log" 2>&1 &
PIDS+=($!)
wait_for "$WORK/circle-1.log" "waiting for start"
as viewer ls                                          # circle-1 (vehicle 1): waiting for start
as operator send 1 start_mission agent=circle-1
echo "== Ctrl-C stops everything (the circle agent hands over with RTL if still flying)"
as viewer ls --watch                                  # its states as it flies
