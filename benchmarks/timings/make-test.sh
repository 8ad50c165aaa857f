#!/bin/bash
# make test's time on this machine, for the speed note and the README (a test holds both to the
# committed output). Run it from the repository root on a machine with nothing else running:
#   bash benchmarks/timings/make-test.sh > benchmarks/timings/make-test.txt
set -e
echo "date $(date -u +%Y-%m-%d)"
echo "cores $(nproc)"
a=$(date +%s.%N)
make test > /tmp/make-test.log 2>&1
b=$(date +%s.%N)
grep -oE "^[0-9]+ passed" /tmp/make-test.log | tail -1 | awk '{print "passed", $1}'
printf "wall %.0f s\n" "$(echo "$b - $a" | bc)"
