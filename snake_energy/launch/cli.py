"""``swim``: plan, choose a domain, start the nodes, follow the swim, stop, analyse the bag, summarise.

Exit codes: 0 the swim reached its end (distance, path or duration), 1 it did not or a node failed,
2 a usage error (nothing started), 130 interrupted.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import yaml

from snake_energy.launch.plan import LaunchError, SwimPlan, build_parser, custom_data_file, make_plan
from snake_energy.launch.processes import Children, check_plan_scheduling
from snake_energy.launch.progress import format_summary
from snake_sim.cli.json_output import json_safe


def main(argv: Sequence[str] | None = None) -> int:
    """``swim``: the exit code (0 when the swim reached its end, 2 for a usage error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        plan = make_plan(args, os.sched_getaffinity(0))
        for line in plan.warnings:
            print(f"swim: warning: {line}", file=sys.stderr)
        check_plan_scheduling(plan.scheduling)
    except LaunchError as exc:
        parser.error(str(exc))
    return run(plan, parser.error)


def join_a_domain(plan: SwimPlan) -> tuple[int, list[str]]:
    """Choose the swim's domain (snake_energy.launch.ros.domain) and enter it; (it, the observers there)."""
    from snake_energy.launch.ros.domain import choose_domain  # costly: rclpy

    domain, observers = choose_domain(plan.domain_id, os.environ.get("ROS_DOMAIN_ID"))
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    joined = f", joining {', '.join(observers)}" if observers else ""
    print(f"swim: ROS domain {domain} (ROS_DOMAIN_ID={domain} to watch it){joined}", file=sys.stderr, flush=True)
    return domain, observers


def run(plan: SwimPlan, refuse: Callable[[str], None]) -> int:
    """Start the plan's nodes, choose the domain meanwhile, follow the swim, stop them; print the
    summary; the exit code. The nodes import their modules while the domain check listens, and join
    ROS when it is done (snake_sim.ros.launch_gate); ``refuse`` reports a domain that cannot be used (a
    usage error: nothing has run) and does not return."""
    from snake_energy.launch.ros.watcher import watch  # costly: rclpy

    def on_signal(_signum, _frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)  # a closed terminal stops the swim cleanly, as Ctrl-C does
    children = Children(plan.scheduling, plan.log_dir)
    try:
        hand_custom_data(plan)
        for spec in plan.nodes:
            children.spawn(spec)
        try:
            domain, observers = join_a_domain(plan)
        except LaunchError as exc:
            stop_all(plan, children, interrupted=True)  # at their gates: they leave with nothing done
            refuse(str(exc))
        children.open_gates(domain)
        if plan.scheduling.other_cpus is not None:
            os.sched_setaffinity(0, plan.scheduling.other_cpus)  # the launcher follows beside the other nodes
        summary = watch(plan, children, observers)
    except KeyboardInterrupt:
        print("swim: interrupted; stopping the nodes", file=sys.stderr)
        stop_all(plan, children, interrupted=True)  # no waiting for the recorder's backlog
        return 130
    except LaunchError as exc:
        stop_all(plan, children, interrupted=True)
        report_failure(plan, children, exc)
        return 1
    stop_all(plan, children, bag=plan.bag)
    return finish(plan, summary)


def hand_custom_data(plan: SwimPlan) -> None:
    """Write the bag's custom data where the recorder reads it (LaunchError if it cannot be written)."""
    if plan.bag is None:
        return
    plan.bag.parent.mkdir(parents=True, exist_ok=True)
    try:
        custom_data_file(plan.bag).write_text(yaml.safe_dump(dict(plan.custom_data)))
    except OSError as exc:
        raise LaunchError(f"cannot hand the recorder its custom data ({custom_data_file(plan.bag)}): "
                          f"{exc.strerror or exc}") from None


def stop_all(plan: SwimPlan, children: Children, interrupted: bool = False, bag: Path | None = None) -> None:
    """Stop every child (a second signal meanwhile only says so) and remove the custom data file;
    ``bag``: first let the recorder write its backlog."""
    with signals_deferred():
        children.stop(bag, interrupted=interrupted)
    remove_custom_data_file(plan)


def report_failure(plan: SwimPlan, children: Children, exc: LaunchError) -> None:
    """The failure in one line, and the recorder's last words if it is what failed."""
    print(f"swim: {exc}", file=sys.stderr)
    name = plan.recorder
    recorder = children.procs.get(name) if name is not None else None
    if name is not None and recorder is not None and recorder.returncode not in (
            None, 0, -signal.SIGINT, -signal.SIGTERM):
        print(f"swim: {children.last_line(name)}", file=sys.stderr)
        if plan.bag is not None and not (plan.bag / "metadata.yaml").is_file():
            print(f"swim: the bag is unfinished: run snake-bag recover {plan.bag}", file=sys.stderr)


def finish(plan: SwimPlan, summary: dict) -> int:
    """After the nodes stopped: the bag's analysis, the summary, the cross-check; the exit code."""
    summary.update(params_file=str(plan.params_file), mode=plan.mode, composed=plan.composed,
                   gait_period=plan.gait_period)
    if plan.external_controller is not None:
        summary["external_controller"] = plan.external_controller[0]
    disagreement = None
    if plan.bag is not None:
        summary["bag"] = str(plan.bag)
        try:
            summary["analysis"] = analyze_bag(plan.bag, plan.plots)
        except KeyboardInterrupt:
            print(f"swim: interrupted during the bag's analysis; the bag is complete: snake-bag analyze {plan.bag}",
                  file=sys.stderr)
            return 130
        disagreement = disagreements(summary, summary["analysis"])
    print_summary(plan, summary)
    if disagreement:
        print(f"swim: the monitor's figures and the bag's analysis disagree ({disagreement}): a node other than "
              "the suite's may have published into the run; the result is not trusted", file=sys.stderr)
        return 1
    ran_its_time = plan.duration is not None and summary["sim_time"] >= plan.duration - 0.05
    return 0 if summary["reached"] or ran_its_time else 1


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """While the nodes stop (bounded: SIGKILL follows SIGTERM), another Ctrl-C, SIGTERM or SIGHUP says
    so instead of leaving a traceback and a half-stopped swim."""
    def on_signal(_signum, _frame) -> None:
        print("swim: already stopping the nodes; the recorder is finishing the bag", file=sys.stderr, flush=True)

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


AGREEMENT = 1e-6  # relative: the monitor and the analysis do the same sums on the same messages (test_snake_bag: 1e-9)


def disagreements(summary: dict, analysis: dict) -> str:
    """The figures on which the swim's summary (the live monitor) and the bag's analysis differ, as text
    ('' when they agree, or when the analysis failed, which is reported on its own)."""
    out = []
    for key in ("energy", "cot", "p_avg", "v_bar", "distance"):
        live, recorded = summary.get(key), analysis.get(key)
        if not (isinstance(live, int | float) and isinstance(recorded, int | float)
                and math.isfinite(live) and math.isfinite(recorded)):
            continue
        if abs(live - recorded) > AGREEMENT * max(abs(live), abs(recorded), 1e-12):
            out.append(f"{key} {live:.6g} against {recorded:.6g}")
    return ", ".join(out)


def remove_custom_data_file(plan: SwimPlan) -> None:
    """Remove the custom data file handed to the recorder."""
    if plan.bag is not None:
        custom_data_file(plan.bag).unlink(missing_ok=True)


def print_summary(plan: SwimPlan, summary: dict) -> None:
    """The swim's summary and the bag's analysis, as lines or one JSON object."""
    if plan.json:
        print(json.dumps(json_safe(summary)))
        return
    print(format_summary(summary, plan.distance))
    if plan.bag is None:
        return
    from snake_energy.analysis.analyze import format_summary as format_analysis  # costly: rosbags

    print(f"bag: {plan.bag}")
    analysis = summary["analysis"]
    print(format_analysis(analysis) if "error" not in analysis else f"  analysis failed: {analysis['error']}")
    if analysis.get("plots"):
        print(f"  plots: {Path(analysis['plots'][0]).parent}")


def analyze_bag(bag: Path, plots: bool = True) -> dict:
    """The bag's analysis (and its plots) as a JSON-ready dict, or {'error': ...}."""
    from snake_energy.analysis.analyze import AnalysisError, analyze  # costly: numba, rosbags

    try:
        summary, data = analyze(bag, None, None, None)
        summary["plots"] = []
        if plots:
            from snake_energy.analysis.plots import plot  # costly: matplotlib

            out = bag / "analysis"
            out.mkdir(exist_ok=True)
            summary["plots"] = [str(p) for p in plot(data, out)]
    except AnalysisError as exc:
        return {"error": str(exc)}
    return json_safe(summary)


if __name__ == "__main__":
    sys.exit(main())
