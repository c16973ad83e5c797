"""`make demo`: the whole stack on Scenario 2, and the page to fly it from.

Starts, on the first instance whose ports are free: the SITL (``--world scenario2``),
the web ground station (which uploads the Scenario 2 mission as soon as the vehicle is
connected) and, once the vehicle holds that mission, the companion (``--arm``: the
page's "Start inspection" button makes it arm and fly). Prints the URL to open.
Ctrl-C (or SIGTERM) stops all three: SIGTERM to each, a wait, then SIGKILL.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from missions.wire.ports import Ports, free_instance  # noqa: E402

STOP_TIMEOUT_S = 10.0


class Child:
    """A child process; with ``watch`` its output is relayed line by line and kept."""

    def __init__(self, name: str, args: list[str], *, watch: bool = False) -> None:
        self.name = name
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen([sys.executable, *args], cwd=REPO, env=env, text=True,
                                     stdout=subprocess.PIPE if watch else None,
                                     stderr=subprocess.STDOUT if watch else None)
        self.lines: list[str] = []
        if watch:
            threading.Thread(target=self._relay, daemon=True).start()

    def _relay(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line.rstrip())
            print(line, end="", flush=True)

    def find(self, pattern: str) -> re.Match[str] | None:
        for line in list(self.lines):
            if m := re.search(pattern, line):
                return m
        return None

    @property
    def alive(self) -> bool:
        return self.proc.poll() is None


def stop_all(children: list[Child]) -> None:
    for child in reversed(children):
        if child.alive:
            child.proc.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for child in reversed(children):
        try:
            child.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            print(f"demo: {child.name} did not stop in {STOP_TIMEOUT_S:.0f} s: killing it",
                  flush=True)
            child.proc.kill()
            child.proc.wait()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speedup", default="1", help="SITL speed-up (default 1)")
    parser.add_argument("--port", default="8080", help="web page port (default 8080)")
    args = parser.parse_args()
    instance = free_instance(candidates=list(range(100)))
    ports = Ports.for_instance(instance)
    stopping = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stopping.set())
    signal.signal(signal.SIGTERM, lambda *_: stopping.set())

    children = [Child("sitl", ["-m", "sitl", "--instance", str(instance), "--speedup",
                               args.speedup, "--world", "scenario2"])]
    children.append(Child("gcs", ["-m", "gcs", "--instance", str(instance), "--world",
                                  "scenario2", "--scenario", "scenario2", "--upload",
                                  "--port", args.port], watch=True))
    gcs = children[-1]
    url = None
    companion_started = False
    companion_reported = False
    try:
        while not stopping.is_set():
            dead = [c.name for c in children[:2] if not c.alive]
            if dead:
                print(f"demo: {', '.join(dead)} exited; stopping", flush=True)
                return 1
            if companion_started and not companion_reported and not children[2].alive:
                companion_reported = True  # after a flight it is done; the rest stays up
                print(f"demo: companion exited ({children[2].proc.returncode}); the SITL "
                      "and the page stay up until Ctrl-C", flush=True)
            if url is None and (m := gcs.find(r"gcs: open (http://\S+)")):
                url = m.group(1)
            if not companion_started and gcs.find(r"mission upload done"):
                children.append(Child("companion", [
                    "-W", "ignore::RuntimeWarning", "-m", "companion", "--connect",
                    f"udpin://127.0.0.1:{ports.offboard_remote}", "--arm",
                    "--camera", str(ports.camera), "--annotated", str(ports.annotated_camera),
                    "--world", "scenario2",  # the known line: the clearance rule
                    "--estimate", "mocap"]))  # the SITL's estimate is its truth here
                companion_started = True
                print(f"""
demo: instance {instance} running (Ctrl-C stops everything).
  Ground station:  {url}
                   Scenario 2 is on the vehicle: press "Start inspection" (the companion
                   arms and flies it), watch the Flight tab, the trail and the error plot.
  QGroundControl:  TCP 127.0.0.1:{ports.tcp} (the GCS page holds UDP {ports.gcs_remote})
  MAVProxy:        mavproxy.py --master tcp:127.0.0.1:{ports.tcp}
""", flush=True)
            stopping.wait(0.2)
    finally:
        print("demo: stopping", flush=True)
        stop_all(children)
    return 0


if __name__ == "__main__":
    sys.exit(main())
