"""Run cases in parallel through any concurrent.futures-style executor (process pool, Dask)."""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.guidance import PathSpec
from snake_control.pd import JointPD
from snake_energy.experiments.path_swim import path_swim
from snake_energy.experiments.study.grid import Case
from snake_energy.experiments.swim import SwimError, SwimOptions, SwimResult, swim
from snake_sim import defaults
from snake_sim.cli.progress import progress as progress_bar
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset

if TYPE_CHECKING:
    from snake_energy.experiments.fast_swim import FastSwimResult

T_MAX = 400.0  # s: a cap for swims that never settle; settled ones finish in closed form


def run_case(case: Case, engine: str = "fast", rtol: float = 1e-4, atol: float = 1e-4, t_max: float = T_MAX,
             joint_limit_deg: float = defaults.JOINT_LIMIT_DEG, extrapolate: bool = True,
             method: str = "Radau") -> dict:
    """One swim: every parameter of the case, every metric, whether the distance was reached, and the
    validity flags (largest joint angle, beyond the joint limit, when links first cross: NaN if never).
    The fast engine stops integrating at the periodic steady state and finishes in closed form
    (``extrapolate``; snake_energy.experiments.periodic); the row says whether and from which cycle."""
    current = (case.current_x, case.current_y) if (case.current_x or case.current_y) else None
    model = SnakeModel(load_preset(case.preset, n=case.n, current=current))
    controller = GaitController(Gait.from_degrees(case.n, case.alpha, case.omega, case.delta, case.gamma, case.gait),
                                JointPD.create(case.n - 1, feedforward=case.feedforward))
    options = SwimOptions(distance=case.distance, rtol=rtol, atol=atol, initial_rates=case.initial_rates,
                          t_max=t_max, extrapolate=extrapolate and engine == "fast", method=method)
    start = time.perf_counter()
    row = case.as_dict()
    if case.path:
        return path_row(case, controller, model, row, start, t_max)
    try:
        result: SwimResult | FastSwimResult
        if engine == "fast":
            from snake_energy.experiments.fast_swim import fast_swim  # costly: numba

            result = fast = fast_swim(model, controller, options)
            periodic = fast.periodic_dict()
        else:
            result = swim(model, controller, options)
            periodic = {"extrapolated": False, "extrapolated_from_cycle": None, "circle_radius": None,
                        "never_arrives": ""}
        row.update(result.metrics.to_dict())
        row.update(periodic)
        # Physical validity (the model has no contact): the figures keep these swims, the CSV flags them.
        row["max_joint_angle_deg"] = math.degrees(result.max_joint_angle)
        row["beyond_joint_limit"] = row["max_joint_angle_deg"] > joint_limit_deg
        crossing = result.first_link_crossing
        row["links_cross_at"] = math.nan if crossing is None else crossing
        row["error"] = ""
    except SwimError as exc:
        row.update(reached=False, error=str(exc))
    row["v_distance"] = (row.get("distance", math.nan) / row["time_to_distance"]
                         if row.get("reached") else math.nan)  # 4 m / time-to-4 m
    row["wall_seconds"] = time.perf_counter() - start
    row["engine"] = engine
    return row


def path_row(case: Case, controller, model, row: dict, start: float, t_max: float) -> dict:
    """A path-following case: the fixed-step engine the nodes use (snake_energy.experiments.path_swim)."""


    spec = PathSpec.from_mapping(yaml.safe_load(Path(case.path).read_text()))
    try:
        result = path_swim(controller, spec, preset=case.preset, n=case.n, current=tuple(model.params.current),
                           initial_pose=(case.start_x, case.start_y, math.radians(case.start_heading)), t_max=t_max)
        row.update(result.metrics(), error="")
    except SwimError as exc:
        row.update(reached=False, error=str(exc))
    row["wall_seconds"] = time.perf_counter() - start
    row["engine"] = "fixed_step"
    return row


def warm_up() -> None:
    """Compile (or load from numba's cache) the fast path once before workers start."""

    run_case(Case("warm-up", 5, "lateral_undulation", 20.0, 90.0, 30.0, distance=0.05))


def run_cases(cases: Iterable[Case], executor: cf.Executor | None = None, jobs: int | None = None,
              progress: bool = True, task: Callable[[Case], dict] = run_case) -> list[dict]:
    """Rows in the order of ``cases``. Without an executor: a process pool over ``jobs`` (default: all cores)."""
    cases = list(cases)
    with progress_bar(len(cases), "study", unit="swim", enabled=progress and bool(cases)) as bar:
        if executor is None and (jobs or os.cpu_count() or 1) == 1:
            rows = []
            for c in cases:
                rows.append(task(c))
                bar.update()
            return rows
        pool = executor if executor is not None else cf.ProcessPoolExecutor(max_workers=jobs or os.cpu_count())
        try:
            futures = {pool.submit(task, c): i for i, c in enumerate(cases)}
            done: list[dict | None] = [None] * len(cases)
            for fut in cf.as_completed(futures):
                done[futures[fut]] = fut.result()
                bar.update()
        finally:
            if executor is None:
                pool.shutdown()
    return [row for row in done if row is not None]  # every future answered, or its error was raised


def dask_executor(address: str):
    """A concurrent.futures executor on a Dask distributed cluster (``tcp://host:port``)."""
    from distributed import Client  # costly: dask

    client = Client(address)
    return client, client.get_executor()
