#!/bin/bash
# The getting-data page's "How long it takes": each step into an empty folder, on a machine with
# nothing else running. Prints one "key value" line a figure; the page's table is checked
# against the committed output (tests/docs/test_note_figures.py):
#   bash benchmarks/timings/getting-data.sh | tee benchmarks/timings/getting-data.txt
# Run it with the project's environment active (source .venv/bin/activate). Uses /tmp/gd
# (removed first) and port 8765 on 127.0.0.1.
set -e
S=/tmp/gd; rm -rf $S; mkdir -p $S
echo "date $(date -u +%Y-%m-%d)"
echo "cores $(nproc)"
echo "machine $(uname -m) $(python -c 'import platform; print(platform.python_version())')"
t() { local name=$1; shift; local a b; a=$(date +%s.%N); "$@" > $S/$name.log 2>&1; b=$(date +%s.%N); printf "%s %.0f s\n" "$name" "$(echo "$b - $a" | bc)"; }
export MINARI_DATASETS_PATH=$S/built
t build droneoffline datasets build --all --workers 2
du -sb $S/built | awk '{print "built bytes", $1}'
find $S/built -name metadata.json | wc -l | awk '{print "built datasets", $1}'
t release droneoffline datasets release --all --out $S/release
du -sb $S/release | awk '{print "release bytes", $1}'
ls $S/release/*.tar.gz | wc -l | awk '{print "archives", $1}'
python -m http.server 8765 --bind 127.0.0.1 --directory $S/release > $S/http.log 2>&1 & HP=$!
sleep 2
export MINARI_DATASETS_PATH=$S/got
t get droneoffline datasets get --all --mirror http://127.0.0.1:8765/
t verify droneoffline datasets verify
kill $HP
export MINARI_DATASETS_PATH=$S/one
t get-one droneoffline datasets get hover-noisy-expert-v1
grep -c "matches" $S/build.log | awk '{print "build matches", $1}'
grep -c " OK " $S/verify.log | awk '{print "verify matches", $1}'
