#!/bin/bash
# The speed note's figures, on a machine with nothing else running: each bench's JSON lines,
# after one line naming the machine, for the speed note's tables. Run it with the project's
# environment active (source .venv/bin/activate):
#   bash benchmarks/timings/speed.sh > benchmarks/timings/speed.jsonl
set -e
python - <<'PY'
import datetime, json, os, platform
print(json.dumps({"bench": "machine", "date": datetime.date.today().isoformat(), "cores": os.cpu_count(),
                  "platform": platform.platform(), "python": platform.python_version()}))
PY
droneoffline bench env --task hover
droneoffline bench collect --task hover --workers 2
droneoffline bench collect --task hover --workers 1
droneoffline bench train --preset cpu --scale 4 --algos cql,adv-cql --compiled
droneoffline bench train
droneoffline bench sweep
