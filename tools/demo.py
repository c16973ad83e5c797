"""`make demo`: start the stack on a bundled scenario and tell the user how to connect.

Until the companion and the ground station exist this starts the SITL alone, on the
first instance whose ports are free, and prints the connection strings for MAVSDK,
MAVProxy and QGroundControl. Ctrl-C stops everything cleanly.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sitl.server import Ports, free_instance  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speedup", default="1")
    args = parser.parse_args()
    instance = free_instance(candidates=list(range(100)))
    ports = Ports.for_instance(instance)
    cmd = [sys.executable, "-m", "sitl", "--instance", str(instance), "--speedup", args.speedup,
           "--spawn", "1.2,0,0"]
    proc = subprocess.Popen(cmd, cwd=REPO)
    print(f"""
demo: SITL instance {instance} running (Ctrl-C to stop). Connect with:
  QGroundControl:  Application Settings > Comm Links > TCP, host 127.0.0.1, port {ports.tcp}
                   (or just listen on UDP {ports.gcs_remote}: QGC's default)
  MAVProxy:        mavproxy.py --master tcp:127.0.0.1:{ports.tcp}
  MAVSDK (Python): System().connect("udpin://127.0.0.1:{ports.offboard_remote}")
  pymavlink:       mavutil.mavlink_connection("udpin:127.0.0.1:{ports.gcs_remote}")
  Mission:         missions/scenarios/scenario1.plan (upload it from QGC or MAVProxy)
""", flush=True)
    signal.signal(signal.SIGINT, lambda *_: proc.terminate())
    signal.signal(signal.SIGTERM, lambda *_: proc.terminate())
    return proc.wait()


if __name__ == "__main__":
    sys.exit(main())
