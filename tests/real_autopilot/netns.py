"""A private network namespace for a real autopilot and everything that talks to it.

PX4 and ArduPilot SITL bind 0.0.0.0 with no option to change it, so they run inside a
network namespace whose only interface is its own loopback: nothing they open is reachable
from the host or its network. The namespace is held open by a `sleep` process started with
`unshare -n`; other processes join it with `nsenter --net=/proc/PID/ns/net`, and this
process opens sockets in it from a short-lived thread that calls setns(2) (a network
namespace is per thread on Linux, and a socket stays in the namespace it was created in).
Needs root (CAP_SYS_ADMIN), as `unshare -n` does.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import threading
from collections.abc import Callable, Sequence
from typing import TypeVar

T = TypeVar("T")

CLONE_NEWNET = 0x40000000


def netns_unavailable_reason() -> str | None:
    """Why a private network namespace cannot be made here, or None if it can."""
    if os.geteuid() != 0:
        return "needs root to make a network namespace (unshare -n)"
    for tool in ("unshare", "nsenter", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} not installed"
    return None


class NetNamespace:
    """A network namespace with loopback up, alive until close()."""

    def __init__(self) -> None:
        # `ip link set lo up` first, then a holder that lives until we kill it or this
        # process goes away (its stdin is our pipe: `cat` ends when the pipe closes).
        self._holder = subprocess.Popen(
            ["unshare", "-n", "--", "sh", "-c",
             "ip link set lo up && echo up && exec cat >/dev/null"],
            stdout=subprocess.PIPE,
            stdin=subprocess.PIPE,
            text=True,
        )
        assert self._holder.stdout is not None
        line = self._holder.stdout.readline().strip()
        if line != "up":
            self._holder.kill()
            raise RuntimeError("could not bring loopback up in a new network namespace")
        self.path = f"/proc/{self._holder.pid}/ns/net"

    def command(self, argv: Sequence[str]) -> list[str]:
        """argv wrapped to run inside this namespace."""
        return ["nsenter", f"--net={self.path}", "--", *argv]

    def popen(self, argv: Sequence[str], **kwargs) -> subprocess.Popen:
        return subprocess.Popen(self.command(argv), **kwargs)

    def run_inside(self, fn: Callable[[], T]) -> T:
        """Call fn in a thread that has joined this namespace (sockets fn opens stay in it)."""
        result: list[T] = []
        error: list[BaseException] = []

        def body() -> None:
            try:
                libc = ctypes.CDLL(None, use_errno=True)
                fd = os.open(self.path, os.O_RDONLY)
                try:
                    if libc.setns(fd, CLONE_NEWNET) != 0:
                        err = ctypes.get_errno()
                        raise OSError(err, f"setns: {os.strerror(err)}")
                finally:
                    os.close(fd)
                result.append(fn())
            except BaseException as exc:
                error.append(exc)

        thread = threading.Thread(target=body, name="netns-open")
        thread.start()
        thread.join()
        if error:
            raise error[0]
        return result[0]

    def close(self) -> None:
        if self._holder.poll() is None:
            self._holder.kill()
            self._holder.wait(timeout=10)
        for pipe in (self._holder.stdin, self._holder.stdout):
            if pipe is not None:
                pipe.close()

    def __enter__(self) -> NetNamespace:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
