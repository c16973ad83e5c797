"""Start and stop the real autopilots (PX4 SIH, ArduCopter SITL) inside a NetNamespace.

Where they are comes from the environment, never from a path in the repository:
PX4_SITL_DIR (a PX4 SITL build: bin/px4 and etc/) and ARDUPILOT_SITL (the arducopter
binary, with copter.parm beside it). `.ci/run` sets both when it finds them.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

from tests.real_autopilot.netns import NetNamespace

# The field the tests fly in (PX4's default SIH location); altitude AMSL in metres.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_M = 488.0
HOME = (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M)


def planned_home(scenario: str) -> tuple[float, float, float]:
    """Where the autopilot starts for a bundled scenario: its plan's home, the take-off
    pad beside the line (0.3 m high in the world, where our SITL spawns), so that the
    plan's legs (relative to that home) fly where they fly in our SITL and the paper. The
    autopilot's own ground is flat: the pad's height is the world's (``--home-height``)
    and the companion's (``--line-height``, ``--line-datum home``)."""
    from missions.plan_file import load_plan
    from missions.scenarios import scenario_path

    lat, lon, _ = load_plan(scenario_path(scenario)).planned_home
    return lat, lon, HOME_ALT_M


def px4_dir() -> Path | None:
    value = os.environ.get("PX4_SITL_DIR")
    if not value:
        return None
    path = Path(value)
    return path if (path / "bin" / "px4").is_file() else None


def ardupilot_binary() -> Path | None:
    value = os.environ.get("ARDUPILOT_SITL")
    if not value:
        return None
    path = Path(value)
    return path if path.is_file() else None


def px4_unavailable_reason() -> str | None:
    if not os.environ.get("PX4_SITL_DIR"):
        return "PX4_SITL_DIR is not set (a PX4 SITL build with bin/px4 and etc/)"
    if px4_dir() is None:
        return f"PX4_SITL_DIR={os.environ['PX4_SITL_DIR']} has no bin/px4"
    return None


def ardupilot_unavailable_reason() -> str | None:
    if not os.environ.get("ARDUPILOT_SITL"):
        return "ARDUPILOT_SITL is not set (the arducopter SITL binary)"
    if ardupilot_binary() is None:
        return f"ARDUPILOT_SITL={os.environ['ARDUPILOT_SITL']} is not a file"
    return None


def _stop_group(process: subprocess.Popen) -> None:
    """End a process started with start_new_session and its children: SIGTERM, then
    SIGKILL after 10 s."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)


class _InstanceLock:
    """A PX4 instance number no other process on this machine uses.

    The network ports are private to the namespace, but PX4 keeps its command socket at
    /tmp/px4-sock-N on the shared file system, so N must be unique machine-wide.
    """

    def __init__(self, first: int = 0, last: int = 99) -> None:
        self.instance = -1
        for n in range(first, last + 1):
            fd = os.open(f"/tmp/powerline-px4-instance-{n}.lock", os.O_CREAT | os.O_RDWR, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            if os.path.exists(f"/tmp/px4-sock-{n}"):
                # Left by a PX4 killed without shutdown, or in use by someone else's PX4.
                os.close(fd)
                continue
            self._fd = fd
            self.instance = n
            return
        raise RuntimeError("no free PX4 instance number")

    def release(self) -> None:
        if self.instance >= 0:
            os.close(self._fd)
            self.instance = -1


@dataclass
class Px4Ports:
    """UDP ports (inside the namespace) of one PX4 instance."""

    offboard_remote: int  # PX4's onboard/API link sends here: a companion listens on it
    offboard_local: int  # ... and PX4 listens here
    gcs_local: int  # PX4's GCS link listens here (a GCS sends here first)
    gcs_remote: int


def _px4_command_links(root: Path, bin_dir: Path) -> Path:
    """A bin/ of symbolic links px4, px4-<command> -> PX4's binary.

    PX4's start-up script runs `px4-param`, `px4-mavlink`, ...: links to the one binary,
    which dispatches on its name. A copy of the build may hold them as plain files with
    the link's text ("px4") instead, so they are made afresh in the run's own directory.
    """
    bin_dir.mkdir(parents=True, exist_ok=True)
    binary = (root / "bin" / "px4").resolve()
    for path in [root / "bin" / "px4", *sorted((root / "bin").glob("px4-*"))]:
        link = bin_dir / path.name
        if not link.exists():
            # Scripts (px4-alias.sh) are themselves; everything else is the binary.
            link.symlink_to(path.resolve() if path.suffix == ".sh" else binary)
    return bin_dir


class Px4Sih:
    """PX4 SITL with its SIH simulator and EKF2, one instance inside `netns`."""

    def __init__(self, netns: NetNamespace, workdir: Path, log_name: str = "px4.log", *,
                 home: tuple[float, float, float] = HOME, speed_factor: float = 1.0) -> None:
        """speed_factor: PX4_SIM_SPEED_FACTOR, SIH's simulated time against the wall (PX4
        runs in lockstep with SIH, and its rcS lengthens the link-loss timeouts to match);
        1 is real time. Never taken from this process's environment."""
        root = px4_dir()
        if root is None:
            raise RuntimeError(px4_unavailable_reason() or "PX4 not found")
        self.root = root
        self.netns = netns
        self.workdir = workdir
        self._lock = _InstanceLock()
        self.instance = self._lock.instance
        n = self.instance
        # rcS: offboard 14580+N -> 14540+N (14549 above N=9), GCS 18570+N -> 14550.
        self.ports = Px4Ports(
            offboard_remote=14540 + n if n <= 9 else 14549,
            offboard_local=14580 + n,
            gcs_local=18570 + n,
            gcs_remote=14550,
        )
        self.system_id = n + 1
        workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = workdir / log_name
        env = dict(os.environ)
        env.update(
            PX4_SIMULATOR="sihsim",
            PX4_SIM_MODEL="sihsim_quadx",
            PX4_HOME_LAT=repr(home[0]),
            PX4_HOME_LON=repr(home[1]),
            PX4_HOME_ALT=repr(home[2]),
        )
        env.pop("PX4_SIM_SPEED_FACTOR", None)
        if speed_factor != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speed_factor:g}"
        self.speed_factor = speed_factor
        self.bin_dir = _px4_command_links(root, workdir / "bin")
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        env["PATH"] = f"{self.bin_dir}:{env.get('PATH', '')}"
        self.process = netns.popen(
            [str(self.bin_dir / "px4"), "-i", str(n), "-d", "-w", str(workdir / "rootfs"),
             str(root / "etc")],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def wait_log(self, needle: str, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if needle in self.log_text():
                return True
            if self.process.poll() is not None:
                return False
            time.sleep(0.2)
        return False

    def shell(self, *args: str, timeout_s: float = 10.0) -> str:
        """Run a PX4 shell command (e.g. `param set X 1`) through px4's command client."""
        client = self.bin_dir / f"px4-{args[0]}"
        out = subprocess.run(
            [str(client), "--instance", str(self.instance), *args[1:]],
            capture_output=True, text=True, timeout=timeout_s, check=False,
        )
        return out.stdout + out.stderr

    def stop(self) -> None:
        if self.process.poll() is None:
            try:
                subprocess.run(
                    [str(self.bin_dir / "px4-shutdown"), "--instance", str(self.instance)],
                    capture_output=True, timeout=10, check=False,
                )
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=10)
        sock = Path(f"/tmp/px4-sock-{self.instance}")
        if sock.exists():
            sock.unlink()
        self._log.close()
        self._lock.release()


@dataclass
class ArduPilotPorts:
    """TCP ports (inside the namespace) of one ArduCopter SITL instance."""

    serial0: int  # the GCS / router link; the simulation waits for a client here
    serial1: int  # TELEM1
    serial2: int  # TELEM2: the companion's port of its own


class ArduCopterSitl:
    """ArduCopter SITL (its own multicopter physics, EKF3), one instance inside `netns`.

    Run from an empty working directory (it writes eeprom.bin and logs/ there), with
    ArduPilot's SITL copter defaults (copter.parm beside the binary) plus `params`.
    Instance 0 is used: every port is private to the namespace.
    """

    def __init__(self, netns: NetNamespace, workdir: Path, *, speedup: float = 5.0,
                 params: dict[str, float] | None = None, instance: int = 0,
                 log_name: str = "arducopter.log",
                 home: tuple[float, float, float] = HOME) -> None:
        binary = ardupilot_binary()
        if binary is None:
            raise RuntimeError(ardupilot_unavailable_reason() or "ArduCopter not found")
        self.binary = binary
        self.netns = netns
        self.workdir = workdir
        self.speedup = speedup
        n = instance
        self.ports = ArduPilotPorts(5760 + 10 * n, 5762 + 10 * n, 5763 + 10 * n)
        self.system_id = 1
        workdir.mkdir(parents=True, exist_ok=True)
        defaults = [str(binary.parent / "copter.parm")]
        if params:
            extra = workdir / "extra.parm"
            extra.write_text("".join(f"{k} {v:g}\n" for k, v in params.items()))
            defaults.append(str(extra))
        self.log_path = workdir / log_name
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        self.process = netns.popen(
            [str(binary), "--model", "+", "--speedup", f"{speedup:g}", "--wipe",
             "--defaults", ",".join(defaults), "-I", str(n),
             "--home", f"{home[0]!r},{home[1]!r},{home[2]:g},0"],
            cwd=workdir, stdin=subprocess.DEVNULL, stdout=self._log,
            stderr=subprocess.STDOUT, start_new_session=True,
        )

    def log_text(self) -> str:
        return self.log_path.read_text(errors="replace")

    def stop(self) -> None:
        _stop_group(self.process)
        self._log.close()


class MavProxyRouter:
    """MAVProxy between the autopilot's SERIAL0 and UDP outputs, as docs/real-autopilot.md
    sets it up (--daemon, no console or map, --streamrate=-1 unless told otherwise)."""

    def __init__(self, netns: NetNamespace, workdir: Path, *, master: str,
                 outs: list[str], python: str, log_name: str = "mavproxy.log",
                 streamrate: str | None = "-1") -> None:
        workdir.mkdir(parents=True, exist_ok=True)
        self.log_path = workdir / log_name
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        argv = [python, str(Path(python).with_name("mavproxy.py")), f"--master={master}",
                "--daemon",
                "--non-interactive", f"--state-basedir={workdir}"]
        if streamrate is not None:
            # -1: MAVProxy sends no REQUEST_DATA_STREAM of its own, which would otherwise
            # lower the rates the companion asked for on the same serial port.
            argv.append(f"--streamrate={streamrate}")
        argv += [f"--out={o}" for o in outs]
        self.argv = argv
        self.process = netns.popen(argv, cwd=workdir, stdin=subprocess.DEVNULL,
                                   stdout=self._log, stderr=subprocess.STDOUT,
                                   start_new_session=True)

    def stop(self) -> None:
        _stop_group(self.process)
        self._log.close()
