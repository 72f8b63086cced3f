"""One process per node: the executables started like ``ros2 run`` and stopped with SIGINT."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from dmp_handover.errors import InputError

STOP_TIMEOUT_S = 10.0
#: Set (to anything but empty) to run every node process under ``cProfile``: each writes
#: ``<workdir>/<node>.prof`` when it ends (``python -m pstats`` reads it).
PROFILE_ENV = "DMP_HANDOVER_PROFILE"


def executable_path(executable: str) -> Path:
    """Where an executable is: next to this Python (venv ``bin``, colcon ``lib/dmp_handover``)
    or on ``PATH``.

    Raises
    ------
    InputError
        If it is nowhere.
    """
    here = Path(sys.argv[0]).resolve().parent if sys.argv and sys.argv[0] else None
    for directory in filter(None, (Path(sys.prefix) / "bin", here)):
        candidate = directory / executable
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which(executable)
    if found is None:
        raise InputError(f"executable '{executable}' not found (pip install or colcon build)")
    return Path(found)


def process_cpu_seconds(pid: int) -> float | None:
    """CPU time (user + system, s) process ``pid`` has used so far; None where it has ended or
    the system does not say (read from ``/proc/PID/stat``, Linux)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    except (OSError, IndexError, ValueError, AttributeError):
        return None


def process_wait_seconds(pid: int) -> float | None:
    """Time (s) the threads of process ``pid`` have spent runnable but waiting for a CPU so
    far (the run queue: the second field of ``/proc/PID/task/TID/schedstat``, Linux); None where
    the process has ended or the system does not say. Threads that ended are not counted."""
    total = 0
    try:
        tasks = list(Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return None
    for task in tasks:
        try:
            total += int((task / "schedstat").read_text().split()[1])
        except (OSError, IndexError, ValueError):
            continue  # a thread that ended meanwhile
    return total * 1e-9 if tasks else None


def machine_cpu_seconds() -> dict[str, float] | None:
    """The machine's CPU time so far (s, summed over its CPUs) by what it went to: ``busy``
    (user, nice, system, irq, softirq), ``idle`` (idle, iowait) and ``steal`` (what the
    hypervisor gave other machines while this one had work); None where ``/proc/stat`` does
    not say (not Linux)."""
    try:
        fields = [int(v) for v in Path("/proc/stat").read_text().splitlines()[0].split()[1:9]]
    except (OSError, IndexError, ValueError):
        return None
    user, nice, system, idle, iowait, irq, softirq, steal = fields
    tick = os.sysconf("SC_CLK_TCK")
    return {"busy": (user + nice + system + irq + softirq) / tick, "idle": (idle + iowait) / tick,
            "steal": steal / tick}  # fmt: skip


def can_renice(niceness: int) -> bool:
    """Whether a process started here may run at ``niceness`` (a negative one, a higher
    priority, needs root or CAP_SYS_NICE): ``nice -n N nice`` prints N when it took effect."""
    if niceness in _RENICE_CHECKED:
        return _RENICE_CHECKED[niceness]
    nice = shutil.which("nice")
    ok = False
    if nice is not None:
        done = subprocess.run([nice, "-n", str(niceness), nice], capture_output=True, text=True)
        ok = done.returncode == 0 and done.stdout.strip() == str(niceness)
    if not ok:
        print(f"note: cannot run node processes at niceness {niceness} (needs root or "
              "CAP_SYS_NICE): they run at the default priority", file=sys.stderr)
    _RENICE_CHECKED[niceness] = ok
    return ok


_RENICE_CHECKED: dict[int, bool] = {}


class ProcessGraph:
    """One process per node (built by :func:`build_graph` with ``processes=True``).

    Each node runs its executable with ``--ros-args`` (node name, remappings, a parameter file
    written for it) in its own process group; :meth:`shutdown` sends SIGINT to each group (the
    nodes end cleanly) and kills what is left after a time-out.
    """

    def __init__(self, commands: dict[str, list[str]], workdir: Path, env: dict[str, str]):
        self.commands = commands
        self.workdir = workdir
        self.processes: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}
        for name, command in commands.items():
            log = workdir / f"{name}.log"
            self.logs[name] = log
            with log.open("w") as handle:
                self.processes[name] = subprocess.Popen(
                    command, stdout=handle, stderr=subprocess.STDOUT, env=env,
                    start_new_session=True,
                )  # fmt: skip

    def running(self) -> dict[str, bool]:
        """Node name -> whether its process is still running."""
        return {name: p.poll() is None for name, p in self.processes.items()}

    def cpu_seconds(self) -> dict[str, float | None]:
        """Node name -> :func:`process_cpu_seconds` of its process."""
        return {name: process_cpu_seconds(p.pid) for name, p in self.processes.items()}

    def wait_seconds(self) -> dict[str, float | None]:
        """Node name -> :func:`process_wait_seconds` of its process."""
        return {name: process_wait_seconds(p.pid) for name, p in self.processes.items()}

    def spin_for(self, seconds: float) -> None:
        """Let the processes run for ``seconds``; raise if one of them ends meanwhile."""
        deadline = time.monotonic() + float(seconds)
        while time.monotonic() < deadline:
            ended = [n for n, alive in self.running().items() if not alive]
            if ended:
                raise RuntimeError(
                    f"node process(es) ended: {', '.join(ended)} (logs in {self.workdir})"
                )
            time.sleep(0.05)

    def shutdown(self, timeout_s: float = STOP_TIMEOUT_S) -> dict[str, int]:
        """SIGINT every process group, wait, kill leftovers; return the exit codes."""
        for process in self.processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        codes = {}
        for name, process in self.processes.items():
            try:
                codes[name] = process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                codes[name] = process.wait()
        return codes

    def __enter__(self) -> ProcessGraph:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()


def process_command(name: str, entry: Mapping[str, Any], parameters: Mapping[str, Any],
                     workdir: Path) -> list[str]:  # fmt: skip
    params_file = workdir / f"{name}.params.yaml"
    params_file.write_text(yaml.safe_dump({name: {"ros__parameters": dict(parameters)}}))
    command = [str(executable_path(entry["executable"])), "--ros-args", "-r", f"__node:={name}",
               "--params-file", str(params_file)]  # fmt: skip
    if os.environ.get(PROFILE_ENV):  # each node under cProfile: WORKDIR/<node>.prof at its exit
        command = [sys.executable, "-m", "cProfile", "-o", str(workdir / f"{name}.prof"),
                   *command]  # fmt: skip
    nice = int(entry.get("nice", 0))
    if nice and can_renice(nice):  # a priority the process may take (root, CAP_SYS_NICE)
        command = [shutil.which("nice") or "nice", "-n", str(nice), *command]
    for source, target in entry["remappings"].items():
        command += ["-r", f"{source}:={target}"]
    return command


