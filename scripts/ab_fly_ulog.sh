#!/bin/bash
# The fly A/B of docs/flight_logs.md: `evade fly --start-sim --episodes 3` alternately with a
# checkout that writes ULogs and one that does not (e.g. the commit before them), same config.
# Usage: scripts/ab_fly_ulog.sh WITH_ULOGS_CHECKOUT WITHOUT_CHECKOUT ROUNDS OUT_DIR
# Needs the venv of WITH_ULOGS_CHECKOUT at .venv (or PYTHON=...). Prints one line per run.
set -euo pipefail
with=$1; without=$2; rounds=${3:-2}; out=${4:-/tmp/evade_ab}
py=${PYTHON:-$with/.venv/bin/python}
mkdir -p "$out"
for round in $(seq 1 "$rounds"); do
  for which in with without; do
    dir=$with; [ "$which" = without ] && dir=$without
    cfg=$out/$which$round.yaml
    PYTHONPATH=$with "$py" - "$cfg" <<'PY'
import sys
from pathlib import Path
import yaml
from common.ports import free_port_base
base = free_port_base()
cfg = yaml.safe_load(Path("configs/emulated.yaml").read_text())
cfg["link"]["f"]["url"] = f"udpin://127.0.0.1:{base}"
cfg["link"]["e"]["url"] = f"udpin://127.0.0.1:{base + 1}"
Path(sys.argv[1]).write_text(yaml.safe_dump(cfg))
PY
    load=$(cut -d' ' -f1 /proc/loadavg)
    rm -rf "$out/$which$round"
    (cd "$dir" && PYTHONPATH=$dir nice -n 10 "$py" -m harness.cli.main fly --config "$cfg" \
       --start-sim --episodes 3 --store "$out/$which$round/s.sqlite" --json \
       > "$out/$which$round.json" 2> "$out/$which$round.err") || true
    "$py" -c "import json; s = json.load(open('$out/$which$round.json')); print('$which', $round, 'load', $load, {k: s[k] for k in ('counted', 'realtime_factor', 'autopilot_s', 'wall_s')})"
  done
done
