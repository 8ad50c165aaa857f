#!/usr/bin/env bash
# Commits each run the queue keeps under benchmarks/ as it lands, then makes the pages again
# (maintainers' tool): nohup bash tools/autocommit.sh > runs/autocommit.log 2>&1 &
# `touch runs/autocommit.pause` while committing by hand.
set -u
cd "$(dirname "$0")/.."
# shellcheck disable=SC1091
source .venv/bin/activate
paths=(benchmarks/scenarios benchmarks/budget benchmarks/long benchmarks/cpu benchmarks/gap)
while :; do
  sleep 120
  [[ -e runs/autocommit.pause ]] && continue
  mapfile -t extra < <(ls -d "${paths[@]}" benchmarks/transfer-* 2>/dev/null)  # those that exist
  todo=$(git status --porcelain -- "${extra[@]}" | wc -l)
  [[ "$todo" -eq 0 ]] && continue
  sleep 20  # let a keep that is still copying finish
  [[ -e runs/autocommit.pause ]] && continue
  runs=$(git status --porcelain -uall -- "${extra[@]}" \
    | sed -E 's/^.. //; s#/[^/]*$##' | grep -oE '^.*/seed-[0-9]+' | sort -u | tr '\n' ' ')
  git add -- "${extra[@]}"
  git commit -q -m "runs: ${runs:-results}" || continue
  # hand edits under way in the pages or the code: leave the pages to the next pass, or to hand
  if [[ -n "$(git status --porcelain -- docs README.md datasets droneoffline tests)" ]]; then
    echo "$(date -u +%FT%TZ) pages not made again: uncommitted edits in the tree"
    continue
  fi
  if make -s results-page > runs/results-page.log 2>&1; then
    git add docs README.md datasets
    git commit -q -m "pages made again: ${runs:-results} landed" || true
  else
    echo "$(date -u +%FT%TZ) results-page failed; see runs/results-page.log"
  fi
done
