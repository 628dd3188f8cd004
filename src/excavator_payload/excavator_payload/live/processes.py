"""Starting the installed node executables as child processes on a private ROS domain.

For the live demo, the bench helpers and the integration tests: each run gets
its own ROS_DOMAIN_ID (from the process id, 1..200) and localhost-only
discovery, and `NodeProcesses` always stops what it started (SIGINT, then
SIGKILL after a timeout). The estimator's production log is the run's own
(`production_log`, by default a fresh temporary folder removed on `close()`),
never the user's `$ROS_HOME/excavator_payload/production.db`.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_prefix

NODE_EXECUTABLES = ('sensor_ingest', 'torque_computation', 'payload_estimator')
PIPELINE = 'payload_pipeline'
LOGGING = ('payload_estimator', PIPELINE)
"""The executables that write the production log (parameter `production_log`)."""


def private_domain(salt: int = 0) -> int:
    """A ROS domain id in 1..200 unlikely to be shared with a parallel run."""
    return 1 + (os.getpid() * 7 + salt) % 200


def ros_env(domain: int) -> dict[str, str]:
    """This process's environment on `domain`, discovery limited to this machine."""
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['PYTHONUNBUFFERED'] = '1'
    return env


PACKAGE = 'excavator_payload'


def installed_prefix() -> Path | None:
    """The install prefix of excavator_payload in the ament index (a sourced workspace), if any."""
    try:
        return Path(get_package_prefix(PACKAGE))
    except (PackageNotFoundError, OSError, ValueError, KeyError):
        return None


def executable(name: str) -> str:
    """The installed console script `name`, found as `ros2 run` finds it:
    <prefix>/lib/excavator_payload of the package in the ament index (a colcon workspace,
    `colcon test`); else beside this Python (the development venv's editable install); else on
    PATH."""
    prefix = installed_prefix()
    looked = []
    if prefix is not None:
        candidate = prefix / 'lib' / PACKAGE / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
        looked.append(str(candidate))
    beside = Path(sys.executable).with_name(name)
    if beside.exists():
        return str(beside)
    looked.append(str(beside))
    found = shutil.which(name)
    if found is None:
        raise FileNotFoundError(f'{name}: not installed (not in {", ".join(looked)}, not on PATH)')
    return found


def node_command(name: str, machine_yaml: str | os.PathLike[str],
                 params_yaml: str | os.PathLike[str] | None, sim_time: bool,
                 extra: Sequence[str] = ()) -> list[str]:
    """The command line of one node executable with the machine (and model) parameter files."""
    cmd = [executable(name), '--ros-args', '--params-file', os.fspath(machine_yaml)]
    if params_yaml is not None:
        cmd += ['--params-file', os.fspath(params_yaml)]
    if sim_time:
        cmd += ['-p', 'use_sim_time:=true']
    return cmd + list(extra)


class NodeProcesses:
    """The pipeline (or the three nodes) as child processes; a context manager that always stops
    them."""

    def __init__(self, machine_yaml: str | os.PathLike[str],
                 params_yaml: str | os.PathLike[str], domain: int, pipeline: bool = True,
                 sim_time: bool = True, extra: Sequence[str] = (),
                 log_dir: str | os.PathLike[str] | None = None,
                 production_log: str | os.PathLike[str] | None = None) -> None:
        """`production_log`: the estimator's production log; None: one in a temporary folder of
        this run's own (a fresh log, removed on `close()`)."""
        self.names = (PIPELINE,) if pipeline else NODE_EXECUTABLES
        self._own_folder: str | None = None
        if production_log is None:
            self._own_folder = tempfile.mkdtemp(prefix='excavator_payload_log_')
            production_log = Path(self._own_folder) / 'production.db'
        self.production_log = Path(production_log)
        log_arg = ['-p', f'production_log:={self.production_log}']
        self.commands = [node_command(n, machine_yaml, params_yaml, sim_time,
                                      [*extra, *(log_arg if n in LOGGING else [])])
                         for n in self.names]
        self.env = ros_env(domain)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.procs: list[subprocess.Popen] = []
        self._logs: list = []

    def start(self) -> NodeProcesses:
        for name, cmd in zip(self.names, self.commands, strict=True):
            if self.log_dir is not None:
                self.log_dir.mkdir(parents=True, exist_ok=True)
                log = open(self.log_dir / f'{name}.log', 'w+')  # noqa: SIM115 - closed in stop()
            else:
                log = tempfile.TemporaryFile('w+')  # noqa: SIM115 - closed in stop()
            self._logs.append(log)
            self.procs.append(subprocess.Popen(cmd, env=self.env, stdout=log,
                                               stderr=subprocess.STDOUT))
        return self

    def kill(self, k: int = 0) -> None:
        """kill -9 child k (a watchdog, a power cut of its computer) and wait for it to end."""
        self.procs[k].kill()
        self.procs[k].wait(10)

    def restart(self, k: int = 0) -> subprocess.Popen:
        """Start child k again with the same command; its output goes on in the same log."""
        self.procs[k] = subprocess.Popen(self.commands[k], env=self.env, stdout=self._logs[k],
                                         stderr=subprocess.STDOUT)
        return self.procs[k]

    def output(self) -> str:
        """What the children wrote so far (stdout and stderr), one block per child."""
        texts = []
        for name, log in zip(self.names, self._logs, strict=True):
            log.flush()
            log.seek(0)
            texts.append(f'--- {name}\n{log.read()}')
            log.seek(0, 2)
        return '\n'.join(texts)

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def alive(self) -> bool:
        return all(p.poll() is None for p in self.procs)

    def stop(self, timeout: float = 5.0) -> list[int | None]:
        """SIGINT each child, SIGKILL what is left after timeout; their exit codes."""
        for p in self.procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for p in self.procs:
            try:
                p.wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)
        return [p.returncode for p in self.procs]

    def finish(self) -> tuple[bool, list[int | None], str]:
        """Whether every child was still running, their exit codes once stopped, and what they
        wrote."""
        alive = self.alive()
        codes = self.stop()
        return alive, codes, self.output()

    def __enter__(self) -> NodeProcesses:
        return self.start()

    def close(self) -> None:
        """Stop the children and drop their logs."""
        self.stop()
        for log in self._logs:
            log.close()
        self._logs.clear()
        if self._own_folder is not None:
            shutil.rmtree(self._own_folder, ignore_errors=True)
            self._own_folder = None

    def __exit__(self, *exc: object) -> None:
        self.close()
