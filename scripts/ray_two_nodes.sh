#!/bin/bash
# A two-node Ray cluster on this one machine (a head and a second node with its own ports, 1 CPU each), a fleet
# replay on it with --ray ADDRESS, then both nodes stopped. What a lab does across machines, on one.
#
#   scripts/ray_two_nodes.sh BUNDLE LOGS_DIR OUT_DIR
set -euo pipefail
BUNDLE=${1:?bundle folder}; LOGS=${2:?folder of .mcap logs}; OUT=${3:?output folder}
PY=${PY:-.venv/bin/python}
RAY=$(dirname "$PY")/ray
PORT=${PORT:-6391}
export RAY_AUTH_MODE=${RAY_AUTH_MODE:-token}  # every node and the driver send the token in ~/.ray/auth_token
trap '"$RAY" stop --force >/dev/null 2>&1 || true' EXIT
"$RAY" start --head --num-cpus 1 --port "$PORT" --include-dashboard false --node-manager-port 6392 \
    --object-manager-port 6393 --min-worker-port 11000 --max-worker-port 11199 --disable-usage-stats >/dev/null
"$RAY" start --address "127.0.0.1:$PORT" --num-cpus 1 --node-manager-port 6402 --object-manager-port 6403 \
    --min-worker-port 11200 --max-worker-port 11399 --dashboard-agent-listen-port 6404 --metrics-export-port 6405 \
    --runtime-env-agent-port 6406 --dashboard-agent-grpc-port 6407 --disable-usage-stats >/dev/null
"$PY" -c "import ray; ray.init(address='127.0.0.1:$PORT', log_to_driver=False); n = [x for x in ray.nodes() if x['Alive']]; print(f'cluster: {len(n)} nodes, {int(ray.cluster_resources()[\"CPU\"])} CPUs')"
"$PY" -m s2r replay --policy "$BUNDLE" --mcap "$LOGS" --out "$OUT" --ray "127.0.0.1:$PORT" --no-figures
"$PY" -c "import json; f = json.load(open('$OUT/fleet.json')); print(f'fleet: {f[\"files\"]} logs, {f[\"errors\"]} refused, {f[\"frames\"]} frames'); [print(' ', l['file'].rsplit('/', 1)[-1], l.get('topic', ''), l.get('frames', l.get('error'))) for l in f['logs']]"
