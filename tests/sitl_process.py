"""Start real SITL processes on loopback for integration tests, on free ports."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from missions.wire.ports import MAX_INSTANCE, Ports
from missions.wire.ports import free_instance as _free_instance

__all__ = ["REPO", "SitlProcess", "free_instance", "stop_process", "wait_until"]

REPO = Path(__file__).resolve().parents[1]


def free_instance() -> int:
    """A free SITL instance (1..99) that no other pytest-xdist worker of this run picks.

    Worker k of n (PYTEST_XDIST_WORKER gw<k>, PYTEST_XDIST_WORKER_COUNT n) draws only
    from the instances equal to k + 1 modulo n: two workers checking "free?" at the same
    moment then never both pick one and race to bind it. Without xdist, every instance.
    The draw is shuffled, as missions.wire.ports.free_instance's, so that other runs of
    the suite on the same machine seldom try the same one first.
    """
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    index = int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else 0
    mine = [n for n in range(1, MAX_INSTANCE + 1) if (n - 1) % count == index % count]
    return _free_instance(candidates=random.sample(mine, len(mine)))


def wait_until(what: str, condition: Callable[[], bool], *, timeout_s: float = 60.0,
               poll_s: float = 0.1) -> None:
    """Poll ``condition`` until it holds; AssertionError naming ``what`` after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return
        time.sleep(poll_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """End a child process as an operator would: SIGTERM, then SIGKILL after timeout_s."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


@dataclass
class SitlProcess:
    """A running ``python -m sitl``; stop() ends it with SIGTERM (then SIGKILL)."""

    instance: int
    args: list[str] = field(default_factory=list)
    proc: subprocess.Popen | None = None
    output: list[str] = field(default_factory=list)

    @property
    def ports(self) -> Ports:
        return Ports.for_instance(self.instance)

    def start(self, timeout_s: float = 60.0) -> SitlProcess:
        cmd = [sys.executable, "-m", "sitl", "--instance", str(self.instance), *self.args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=env)
        deadline = time.monotonic() + timeout_s
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.output.append(line.rstrip())
            if "MAVLink TCP" in line:
                # keep draining, or a chatty SITL blocks on a full pipe
                threading.Thread(target=self._drain, daemon=True).start()
                return self
        self.stop()
        raise RuntimeError("SITL did not start:\n" + "\n".join(self.output))

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line.rstrip())

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        return stop_process(self.proc)
