#!/usr/bin/env bash
# The README's main job: set-up (idempotent), then a real evaluation of the VISTA agent with its
# embedded defaults (shipped imaginer, alignment filter, localizer, calibrated scheduler, rules
# reasoner) beside the CoW baseline with the same learned localizer and the privileged oracle, on the
# first EPISODES val episodes of VistaObjectNav-v1 (cow preset). Ends in runs/demo/report.md and report.html (results
# table) beside per-run files; VISTA's per-step traces are in runs/demo/vista/traces/.
# Budget: about 15 minutes on a 2-core CPU machine. Override the size with EPISODES=N WORKERS=W.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh
EPISODES="${EPISODES:-24}"
WORKERS="${WORKERS:-2}"
OUT="${OUT:-runs/demo}"
VM=.venv/bin/vista-mani
$VM datasets verify
run() {  # NAME AGENT [--agent-opt K=V ...]
  local name="$1" agent="$2" rc=0
  shift 2
  local args=(eval --env VistaObjectNav-v1 --split val --preset cow --agent "$agent" "$@"
    --episodes "$EPISODES" --workers "$WORKERS" --seed 0 --out "$OUT/$name")
  $VM "${args[@]}" --resume || rc=$?
  if [ "$rc" -eq 2 ] && [ -f "$OUT/$name/run.json" ]; then
    # --resume refused: the folder holds a run of other code, data or weights (run.json); keep it
    # aside and start afresh rather than mix records
    local old="$OUT/$name.old-$(date +%Y%m%d-%H%M%S)"
    echo "[demo] $OUT/$name is a run of another configuration; moved to $old"
    mv "$OUT/$name" "$old"
    rc=0
    $VM "${args[@]}" || rc=$?
  fi
  [ "$rc" -eq 0 ] || exit "$rc"
}
run vista vista
run cow_learned cow --agent-opt localizer=learned
run oracle oracle
$VM report "$OUT/vista" "$OUT/cow_learned" "$OUT/oracle" --out "$OUT/report.md"
$VM report "$OUT/vista" "$OUT/cow_learned" "$OUT/oracle" --out "$OUT/report.html"
echo
cat "$OUT/report.md"
echo
echo "[demo] results: $OUT/*/episodes.jsonl, $OUT/*/summary.json, report: $OUT/report.md and $OUT/report.html (one self-contained page with per-episode maps)"
