#!/usr/bin/env bash
# A queue worker for the long sweeps (maintainers' tool; one per core):
#   nohup bash tools/worker.sh A > runs/workerA.log 2>&1 &
# Takes the first line of runs/queue.txt not yet in runs/queue.claimed (under runs/queue.lock),
# runs it with bash, records it in runs/queue.done or runs/queue.failed, and goes on until the
# queue is used up. `touch runs/queue.hold` stops it taking new lines; a line stopped half-way
# resumes exactly when run again (remove it from runs/queue.claimed to requeue it).
set -u
cd "$(dirname "$0")/.."
name=${1:?worker name}
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
# shellcheck disable=SC1091
source .venv/bin/activate
touch runs/queue.claimed

next_line() {
  (
    flock 9
    while IFS= read -r line; do
      [[ -z "$line" || "$line" == \#* ]] && continue
      if ! grep -Fxq -- "$line" runs/queue.claimed; then
        printf '%s\n' "$line" >> runs/queue.claimed
        printf '%s\n' "$line"
        break
      fi
    done < runs/queue.txt
  ) 9> runs/queue.lock
}

while :; do
  if [[ -e runs/queue.hold ]]; then sleep 30; continue; fi
  line=$(next_line)
  if [[ -z "$line" ]]; then echo "$(date -u +%FT%TZ) [$name] queue used up"; break; fi
  echo "$(date -u +%FT%TZ) [$name] start: $line"
  if bash -c "$line"; then
    echo "$(date -u +%FT%TZ) [$name] done: $line"
    printf '%s\n' "$line" >> runs/queue.done
  else
    rc=$?
    echo "$(date -u +%FT%TZ) [$name] failed ($rc): $line"
    printf '%s\n' "$line" >> runs/queue.failed
  fi
done
