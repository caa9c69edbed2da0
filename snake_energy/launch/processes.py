"""The swim's child processes: one spawn function for every node (its own session, its scheduling, a
death signal tied to the launcher, its log), and their stop, recorder first. No ROS."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO

from snake_energy.launch.plan import LOOP_NODES, LaunchError, NodeSpec, Scheduling
from snake_sim.ros.launch_gate import GATE_ENV

PR_SET_PDEATHSIG = 1  # linux/prctl.h
AUTOGROUP = Path("/proc/self/autogroup")
AUTOGROUP_RETRY = 0.05  # s; the kernel takes one unprivileged autogroup change per 100 ms system-wide


def die_with_launcher(launcher_pid: int) -> Callable[[], None]:
    """A preexec step: the child gets SIGTERM when the launcher dies, however it dies (kill -9 included;
    Linux PR_SET_PDEATHSIG), so no node outlives the swim and the recorder still finishes its bag. Where
    prctl is unavailable the child simply keeps running."""
    def preexec() -> None:
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            return
        if os.getppid() != launcher_pid:  # the launcher died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


def scheduling(priority: int | None, cpus: set[int] | frozenset[int] | None) -> Callable[[], None]:
    """A preexec step: SCHED_FIFO at ``priority`` and/or the CPU set, inherited by every thread the node
    starts (Fast DDS's included) and kept across exec."""
    def apply() -> None:
        if cpus:
            os.sched_setaffinity(0, cpus)
        if priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    return apply


def lower_priority(nice: int, autogroup: Path = AUTOGROUP, attempts: int = 10) -> None:
    """A preexec step, after the child's setsid: raise its nice value by ``nice`` (every thread it starts
    inherits it) and, where the kernel groups tasks by session (CONFIG_SCHED_AUTOGROUP), its session's
    group's too. With autogroups, each node started in a session of its own competes as one group and a
    thread's nice value only counts inside it, so nice alone would leave the recorder as heavy as the
    simulator. Raising either needs no privilege; a kernel without autogroups has no file to write."""
    if nice <= 0:
        return
    os.nice(nice)
    for _ in range(attempts):
        try:
            autogroup.write_text(str(os.getpriority(os.PRIO_PROCESS, 0)))
            return
        except BlockingIOError:  # EAGAIN: another change within the last 100 ms
            time.sleep(AUTOGROUP_RETRY)
        except OSError:  # no autogroups here, or not ours to change
            return


def check_scheduling(priority: int | None, cpus: set[int] | frozenset[int] | None) -> None:
    """LaunchError (one line) if this machine refuses the setting: try it on a throwaway child."""
    try:
        subprocess.run(["true"], preexec_fn=scheduling(priority, cpus), check=True)
    except (subprocess.SubprocessError, OSError) as exc:
        what = " and ".join(w for w, v in ((f"SCHED_FIFO priority {priority}", priority),
                                             (f"CPUs {sorted(cpus or [])}", cpus)) if v)
        raise LaunchError(f"this machine does not allow {what} ({exc}); it needs CAP_SYS_NICE or an rtprio "
                          "limit (ulimit -r); see docs/ros.md") from None


def check_plan_scheduling(plan: Scheduling) -> None:
    """Every scheduling the plan asks for, tried once before anything starts."""
    if plan.realtime_priority or plan.loop_cpus:
        check_scheduling(plan.realtime_priority, plan.loop_cpus)
    if plan.simulator_cpus is not None:
        check_scheduling(None, plan.simulator_cpus)


def preexec_for(name: str, plan: Scheduling, launcher_pid: int) -> Callable[[], None]:
    """What a child runs before exec: die with the launcher, its placement, priority and nice."""
    owned = die_with_launcher(launcher_pid)
    placed = scheduling(plan.priority_for(name), plan.cpus_for(name))
    nice = plan.nice_for(name)

    def preexec() -> None:
        owned()
        placed()
        lower_priority(nice)

    return preexec


class Children:
    """The swim's processes by node name, each in a session of its own, with its output in
    ``log_dir/<name>.log`` (or, for the process that records, a temporary file whose last line explains
    its death)."""

    def __init__(self, plan: Scheduling, log_dir: Path | None) -> None:
        self.plan, self.log_dir = plan, log_dir
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, IO[str]] = {}
        self.recorder: str | None = None  # the process that writes the bag (NodeSpec.records)
        self.gates: dict[str, int] = {}  # write ends of the start gates still closed (snake_sim.ros.launch_gate)
        self.launcher_pid = os.getpid()
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)

    def spawn(self, spec: NodeSpec) -> subprocess.Popen:
        """Start ``spec``: it imports its modules, then waits at its start gate until :meth:`open_gates`
        names the domain (or :meth:`close_gates` sends it away)."""
        if spec.records:
            self.recorder = spec.name
        kept = self.log_dir is not None or spec.records
        out: IO[str] | int = subprocess.DEVNULL
        if kept:
            out = (self.log_dir / f"{spec.name}.log").open("w+") if self.log_dir else tempfile.TemporaryFile("w+")
            self.logs[spec.name] = out
        read_end, write_end = os.pipe()
        try:
            proc = subprocess.Popen(list(spec.argv), stdout=out, stderr=subprocess.STDOUT if kept else None,
                                    start_new_session=True, env={**os.environ, GATE_ENV: str(read_end)},
                                    pass_fds=(read_end,), preexec_fn=preexec_for(spec.name, self.plan,
                                                                                 self.launcher_pid))
        except BaseException:
            os.close(write_end)
            raise
        finally:
            os.close(read_end)
        self.gates[spec.name] = write_end
        self.procs[spec.name] = proc
        return proc

    def open_gates(self, domain: int) -> None:
        """Let every gated child join ROS ``domain``."""
        for name in list(self.gates):
            fd = self.gates.pop(name)
            try:
                os.write(fd, f"{domain}\n".encode())
            except OSError:
                pass  # it has died already: the watcher reports it
            finally:
                os.close(fd)

    def close_gates(self) -> None:
        """Send the gated children still waiting away: they exit 0 with nothing done."""
        for fd in self.gates.values():
            os.close(fd)
        self.gates.clear()

    def dead(self) -> list[str]:
        """The children that have exited."""
        return [k for k, p in self.procs.items() if p.poll() is not None]

    def last_line(self, name: str) -> str:
        """The last non-empty line ``name`` wrote, or a placeholder."""
        log = self.logs.get(name)
        if log is None:
            return f"(the {name} said nothing)"
        try:
            log.flush()
            log.seek(0)
            lines = [line.strip() for line in log.read().splitlines() if line.strip()]
        except (AttributeError, OSError, ValueError):
            lines = []
        return lines[-1] if lines else f"(the {name} said nothing)"

    def stop(self, bag: Path | None = None, interrupted: bool = False) -> None:
        """The recorder first, while the (idle) nodes are still alive: their reliable writers keep what
        the recorder has not received yet and deliver it while it drains; a node stopped first takes
        those samples with it. With ``bag``, the recorder is first given time to write its backlog.
        ``interrupted``: the swim did not end, so the loop still runs and the recorder would chase it
        until its drain limit; the other nodes stop first and the bag ends where they did (a composed
        process that records stops its own loop before it drains)."""
        self.close_gates()
        name = self.recorder
        others = {k: p for k, p in self.procs.items() if k != name}
        if interrupted:
            stop_processes(others)
        recorder = self.procs.get(name) if name is not None else None
        if name is not None and recorder is not None:
            # A recorder in the loop's own process has written each of the loop's messages as it was
            # published: there is no backlog to wait for.
            if bag is not None and recorder.poll() is None and name not in LOOP_NODES:
                wait_until_recorded(bag)
            if recorder.poll() is None:
                os.killpg(recorder.pid, signal.SIGTERM)
                try:
                    recorder.wait(timeout=120)
                except subprocess.TimeoutExpired:
                    stop_processes({name: recorder})
        stop_processes(others)


def exit_description(returncode: int) -> str:
    """'exited with code 2', or 'was killed by SIGKILL' for a process a signal ended."""
    if returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with code {returncode}"


def stop_processes(procs: dict[str, subprocess.Popen]) -> None:
    """SIGTERM, then SIGKILL: nobody is left behind. Not SIGINT: a node still importing when a start-up
    fails would print a KeyboardInterrupt traceback; SIGTERM ends it silently, and a running node
    treats SIGTERM as it treats Ctrl-C (ros_interface.stop_on_signals)."""
    for sig, wait in ((signal.SIGTERM, 8.0), (signal.SIGKILL, 3.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


def wait_until_recorded(bag: Path, quiet: float = 1.0, limit: float = 120.0) -> None:
    """Wait while the recorder is still writing a backlog: it can fall seconds behind a fast lockstep
    run, and what its publishers still hold is lost when they exit. The bag file grows by a chunk
    (64 KiB, a fraction of a second of the swim's traffic) at a time, so ``quiet`` seconds without
    growth mean caught up."""
    if not sorted(bag.glob("*.mcap")):
        return
    last_size, last_change, start = -1, time.monotonic(), time.monotonic()
    while time.monotonic() - start < limit:
        size = sum(f.stat().st_size for f in sorted(bag.glob("*.mcap")))
        now = time.monotonic()
        if size != last_size:
            last_size, last_change = size, now
        elif now - last_change >= quiet:
            return
        time.sleep(0.1)
