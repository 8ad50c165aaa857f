#!/bin/bash
# The speed note's profile of the CQL family's update, d3rlpy's path (before) and the fused one
# (after), on a machine with nothing else running. Run it with the project's environment active:
#   bash benchmarks/timings/profile.sh > benchmarks/timings/profile.jsonl
set -e
python - <<'PY'
import datetime, json, os, platform
print(json.dumps({"bench": "machine", "date": datetime.date.today().isoformat(), "cores": os.cpu_count(),
                  "platform": platform.platform(), "python": platform.python_version()}))
PY
droneoffline bench profile --algo cql --updates 200 --top 8
droneoffline bench profile --algo adv-cql --updates 200 --top 8
