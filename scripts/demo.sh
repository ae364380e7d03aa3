#!/usr/bin/env bash
# The README's main job: set-up (idempotent), then a real evaluation of the baselines on the val split
# of VistaObjectNav-v1 (cow preset), ending in runs/demo/report.md (results table) beside per-run files.
# Budget: about 15 minutes on a 2-core CPU machine. Override the size with EPISODES=N WORKERS=W.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
EPISODES="${EPISODES:-120}"
WORKERS="${WORKERS:-2}"
OUT="${OUT:-runs/demo}"
VM=.venv/bin/vista-mani
$VM datasets verify
for AGENT in oracle forward random; do
  $VM eval --env VistaObjectNav-v1 --split val --preset cow --agent "$AGENT" \
    --episodes "$EPISODES" --workers "$WORKERS" --seed 0 --out "$OUT/$AGENT" --resume
done
$VM report "$OUT/oracle" "$OUT/forward" "$OUT/random" --out "$OUT/report.md"
echo
cat "$OUT/report.md"
echo
echo "[demo] results: $OUT/*/episodes.jsonl, $OUT/*/summary.json, report: $OUT/report.md"
