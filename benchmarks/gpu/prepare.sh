#!/usr/bin/env bash
# Here (a machine with the registries and PyBullet): what the GPU timing needs and the GPU
# machine lacks. The wheels of the pure-Python packages droneoffline's updates import, pinned
# to the versions of this .venv, go to .whl/; the batches' data (20 PID episodes on hover,
# collected with PyBullet, which has no wheel for the GPU machine's Python 3.12) to .gpu/.
# Both folders are ignored by git and travel with `carry`. Then: benchmarks/gpu/run.sh there.
set -euo pipefail
cd "$(dirname "$0")/../.."
PY=.venv/bin/python
[ -x "$PY" ] || { echo "no .venv here: run 'make install' first" >&2; exit 2; }
rm -rf .whl .gpu && mkdir -p .whl .gpu
pins=()
for name in d3rlpy gymnasium farama-notifications gym-notices structlog dataclasses-json marshmallow; do
  pins+=("$name==$($PY -c "import importlib.metadata as m; print(m.version('$name'))")")
done
$PY -m pip download --quiet --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
  --platform manylinux_2_28_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 \
  -d .whl "${pins[@]}"
# gym (which d3rlpy imports) has no wheel on the index: build its pure-Python one here
$PY -m pip wheel --quiet --no-deps -w .whl "gym==$($PY -c "import importlib.metadata as m; print(m.version('gym'))")"
OMP_NUM_THREADS=1 .venv/bin/droneoffline bench train --save-buffer .gpu/bench-buffer.npz
ls -l .whl .gpu
