#!/bin/bash
# make demo's time on this machine, for the README (a test holds it to the committed output):
# once in a fresh clone, where it creates .venv and installs, and once more there with the
# environment in place (the pipeline alone). Run it from the repository root on a machine with
# nothing else running:
#   bash benchmarks/timings/make-demo.sh > benchmarks/timings/make-demo.txt
set -e
clone=$(mktemp -d)/droneoffline
trap 'rm -rf "$(dirname "$clone")"' EXIT
git clone -q "$(pwd)" "$clone"
echo "date $(date -u +%Y-%m-%d)"
echo "cores $(nproc)"
echo "commit $(git -C "$clone" rev-parse --short HEAD)"
for what in install pipeline; do
  a=$(date +%s.%N)
  make -C "$clone" demo > "/tmp/make-demo-$what.log" 2>&1
  b=$(date +%s.%N)
  printf "%s %.0f s\n" "$what" "$(echo "$b - $a" | bc)"
done
