"""Multi-objective gait optimization (the paper's future work): the Pareto front of forward velocity
against average power (or cost of transportation) for one robot and one gait family.

Each evaluation is one swim of the compiled path (finished in closed form once periodic): the
steady-state v_bar and P_avg (eqs. 3, 23) over the last two cycles and COT (eq. 24) over the distance.
Constraints: v_bar > 0, joint angles within the joint limit, no intersecting links, and optionally a
joint torque limit. The search is optuna's multi-objective TPE sampler (the measured choice, see
:func:`optimize`); fronts are compared with pymoo's hypervolume indicator; `--target-speed` refines
the cheapest front gait that is fast enough with scipy's COBYLA under the speed constraint.

Angles are in degrees and omega in deg/s at this interface, as in every CLI here.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import os
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import yaml

from snake_control.controller import GaitController
from snake_control.gait import Gait, GaitError, LinearEnvelope
from snake_control.pd import JointPD
from snake_energy.experiments.fast_swim import fast_swim
from snake_energy.experiments.study.runner import warm_up
from snake_energy.experiments.swim import SwimError, SwimOptions
from snake_sim import defaults
from snake_sim.cli.progress import progress as progress_bar
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset

OBJECTIVES = ("power", "cot")
FAMILIES = ("lateral_undulation", "eel_like", "envelope")
V_MIN = 1e-4  # m/s: "v_bar > 0", with room for solver noise
FAILED_VIOLATION = 1e3  # constraint value of a swim that failed
BATCH = 10  # gaits asked of the sampler at a time (evaluated in parallel)
STARTUP_TRIALS = 20  # random gaits before TPE models the rest
CONSTRAINT_NAMES = ("v_bar_positive", "joint_limit", "no_crossing_links", "torque_limit")


@dataclass(frozen=True)
class SearchSpace:
    """Bounds of the gait parameters (deg, deg/s; envelope ends are the scaling g at tail and head)."""

    family: str = "lateral_undulation"
    alpha: tuple[float, float] = (5.0, 50.0)
    omega: tuple[float, float] = (30.0, 150.0)
    delta: tuple[float, float] = (0.0, 90.0)
    envelope: tuple[float, float] = (0.0, 1.0)  # bounds of both the tail and the head scaling

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"gait family must be one of {', '.join(FAMILIES)}, got {self.family!r}")
        for name in ("alpha", "omega", "delta", "envelope"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
                raise ValueError(f"{name} bounds must be finite with low <= high, got {lo}, {hi}")
        if self.omega[0] <= 0:
            raise ValueError(f"omega must be > 0, got bounds {self.omega}")

    @property
    def names(self) -> list[str]:
        """The searched parameters' names, in the order of a parameter vector."""
        return ["alpha", "omega", "delta"] + (["tail", "head"] if self.family == "envelope" else [])

    @property
    def lower(self) -> np.ndarray:
        """The lower bounds, in the order of :attr:`names`."""
        bounds = [self.alpha, self.omega, self.delta] + ([self.envelope] * 2 if self.family == "envelope" else [])
        return np.array([b[0] for b in bounds], float)

    @property
    def upper(self) -> np.ndarray:
        """The upper bounds, in the order of :attr:`names`."""
        bounds = [self.alpha, self.omega, self.delta] + ([self.envelope] * 2 if self.family == "envelope" else [])
        return np.array([b[1] for b in bounds], float)

    def contains(self, params: dict) -> bool:
        """Whether ``params`` lie within the bounds."""
        x = np.array([params[k] for k in self.names], float)
        return bool(np.all(x >= self.lower - 1e-9) and np.all(x <= self.upper + 1e-9))


@dataclass(frozen=True)
class Robot:
    """The robot and the swim every evaluation runs: preset, n, current, distance and the constraints."""
    preset: str = defaults.PRESET
    n: int | None = None
    current: tuple[float, float] | None = None
    distance: float = defaults.DISTANCE
    joint_limit_deg: float = defaults.JOINT_LIMIT_DEG
    max_torque: float | None = None  # N m, optional constraint
    rtol: float = 1e-4


@dataclass
class Evaluation:
    """One swim's gait, metrics and constraint values (<= 0: satisfied)."""

    params: dict  # alpha, omega, delta [, tail, head] in deg, deg/s
    v_bar: float = math.nan
    p_avg: float = math.nan
    cot: float = math.nan
    max_joint_angle_deg: float = math.nan
    links_cross: bool = False
    max_torque: float = math.nan
    error: str = ""
    constraints: list[float] = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        """Whether the swim ran and met every constraint."""
        return not self.error and all(g <= 0 for g in self.constraints)

    def objectives(self, objective: str) -> list[float]:
        """What NSGA-II minimizes: (-v_bar, P_avg or COT)."""
        second = self.p_avg if objective == "power" else self.cot
        return [-self.v_bar if math.isfinite(self.v_bar) else 0.0,
                second if math.isfinite(second) else FAILED_VIOLATION]

    def row(self) -> dict:
        """The evaluation as a CSV row."""
        return {**self.params, "v_bar": self.v_bar, "p_avg": self.p_avg, "cot": self.cot,
                "max_joint_angle_deg": self.max_joint_angle_deg, "links_cross": self.links_cross,
                "max_torque": self.max_torque, "feasible": self.feasible, "error": self.error}


def gait_shape(family: str, params: dict):
    """The gait shape the parameters give: a linear envelope, or the family's own."""
    return LinearEnvelope(params["tail"], params["head"]) if family == "envelope" else family


def evaluate(params: dict, family: str, robot: Robot) -> Evaluation:
    """One swim of the gait ``params`` (deg, deg/s) on ``robot``: metrics and constraints."""
    params = {k: float(v) for k, v in params.items()}
    ev = Evaluation(params=params)
    try:
        model = SnakeModel(load_preset(robot.preset, n=robot.n, current=robot.current))
        gait = Gait.from_degrees(model.n, params["alpha"], params["omega"], params["delta"],
                                 shape=gait_shape(family, params))
        controller = GaitController(gait, JointPD.create(model.n - 1))
        result = fast_swim(model, controller, SwimOptions(distance=robot.distance, rtol=robot.rtol, atol=robot.rtol,
                                                          t_max=400.0, extrapolate=True))
    except (SwimError, GaitError, ValueError) as exc:
        ev.error = str(exc)
        ev.constraints = [FAILED_VIOLATION] * (4 if robot.max_torque else 3)
        return ev
    m = result.metrics
    ev.v_bar, ev.p_avg = float(m.v_bar), float(m.p_avg)
    ev.cot = float(m.cot) if m.reached else math.nan
    ev.max_joint_angle_deg = math.degrees(result.max_joint_angle)
    ev.links_cross = result.first_link_crossing is not None
    ev.constraints = [V_MIN - ev.v_bar if math.isfinite(ev.v_bar) else FAILED_VIOLATION,
                      ev.max_joint_angle_deg - robot.joint_limit_deg, 1.0 if ev.links_cross else -1.0]
    if robot.max_torque:
        ev.max_torque = peak_torque(result, controller)
        ev.constraints.append(ev.max_torque - robot.max_torque)
    return ev


def peak_torque(result, controller) -> float:
    """max |u_i| (eq. 20) over the swim's stored states."""
    model = result.model
    lay, D = model.layout, model.mats.D
    phi = result.x[:, lay.theta] @ D.T
    phid = result.x[:, lay.theta_dot] @ D.T
    gait = controller.gait
    refs = gait.reference_from_phase(gait.omega * result.t[:, None])
    return float(np.max(np.abs(controller.pd.torque(phi, phid, *refs))))


class _Evaluate:
    """Picklable evaluation of one parameter vector (for process pools and Dask workers)."""

    def __init__(self, names: list[str], family: str, robot: Robot) -> None:
        self.names, self.family, self.robot = names, family, robot

    def __call__(self, x: Sequence[float]) -> Evaluation:
        return evaluate(dict(zip(self.names, x, strict=True)), self.family, self.robot)


def non_dominated(points: np.ndarray) -> np.ndarray:
    """Indices of the rows not dominated by any other (minimization)."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting  # costly: pymoo

    if len(points) == 0:
        return np.zeros(0, int)
    return np.asarray(NonDominatedSorting().do(points, only_non_dominated_front=True), int)


def hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """pymoo's hypervolume of ``points`` (minimization) up to ``reference``; 0 for no point inside."""
    from pymoo.indicators.hv import HV  # costly: pymoo

    inside = points[np.all(points < reference, axis=1)] if len(points) else points
    return float(HV(ref_point=reference)(inside)) if len(inside) else 0.0


def reference_point(*point_sets: np.ndarray) -> np.ndarray:
    """One reference point for comparing fronts: v_bar = 0 and 10 % above the largest second objective."""
    second = [p[:, 1].max() for p in point_sets if len(p)]
    return np.array([0.0, 1.1 * max(second) if second else 1.0])


@dataclass
class OptimizationResult:
    """What a search found: every evaluation, the front, its hypervolume and the refined gait."""
    evaluations: list[Evaluation]
    front: list[Evaluation]
    objective: str
    wall_time: float
    hypervolume: float
    reference: np.ndarray
    refined: Evaluation | None = None


def optimize(space: SearchSpace, robot: Robot, objective: str = "power", evaluations: int = 200,
             seed: int = 1, batch: int | None = None, executor=None, jobs: int | None = None,
             progress: bool = True, target_speed: float | None = None) -> OptimizationResult:
    """Multi-objective search over ``space`` within ``evaluations`` swims: optuna's TPE sampler
    (multivariate, with the constraints), asked for ``batch`` gaits at a time that run in parallel on
    ``executor`` (any concurrent.futures-style one: a process pool over ``jobs`` by default, Dask's).

    Why TPE: on the benchmark robot (n = 10, 200 swims) its front's hypervolume beats the study grid's
    of the same size, which pymoo's NSGA-II and SMS-EMOA did not reliably do (docs/optimize.md;
    benchmarks/bench_optimize.py prints the ratio)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if evaluations < 10:
        raise ValueError(f"at least 10 evaluations are needed, got {evaluations}")
    task = _Evaluate(space.names, space.family, robot)
    done: list[Evaluation] = []
    workers = jobs or os.cpu_count() or 1
    if executor is None:
        warm_up()
    pool = executor if executor is not None else cf.ProcessPoolExecutor(max_workers=workers)
    start = time.monotonic()
    bar = progress_bar(evaluations, "optimize", unit="swim", enabled=progress)

    def run(xs: np.ndarray) -> list[Evaluation]:
        found = list(pool.map(task, [list(map(float, x)) for x in xs]))
        done.extend(found)
        bar.update(len(found))
        return found

    try:
        search(tpe_study(space, evaluations, seed), space, objective, evaluations, batch or max(BATCH, workers), run)
        refined = refine(space, robot, objective, target_speed, done, run) if target_speed is not None else None
    finally:
        bar.close()
        if executor is None:
            pool.shutdown()
    return result_of(done, objective, time.monotonic() - start, refined)


def tpe_study(space: SearchSpace, evaluations: int, seed: int):
    """An optuna study on two objectives with the TPE sampler, the bounds' trials queued first."""
    import optuna  # costly: optuna and its storage

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)  # multivariate
        sampler = optuna.samplers.TPESampler(seed=seed, multivariate=True,
                                             n_startup_trials=min(STARTUP_TRIALS, evaluations // 3))
    study = optuna.create_study(directions=["minimize", "minimize"], sampler=sampler)
    for params in boundary_trials(space)[: evaluations // 4]:
        study.enqueue_trial(params)
    return study


def search(study, space: SearchSpace, objective: str, evaluations: int, batch: int,
           run: Callable[[np.ndarray], list[Evaluation]]) -> None:
    """Ask the study for ``batch`` gaits at a time, ``run`` them, tell it their objectives and
    constraints, until ``evaluations`` swims have run."""
    done = 0
    while done < evaluations:
        trials = [study.ask() for _ in range(min(batch, evaluations - done))]
        xs = np.array([[t.suggest_float(k, lo, hi) for k, lo, hi in zip(space.names, space.lower, space.upper,
                                                                       strict=True)] for t in trials])
        for trial, ev in zip(trials, run(xs), strict=True):
            for k, g in enumerate(ev.constraints):
                trial.set_constraint(CONSTRAINT_NAMES[k], g)
            study.tell(trial, ev.objectives(objective))
        done += len(trials)


def result_of(done: list[Evaluation], objective: str, wall: float, refined) -> OptimizationResult:
    """The front of the feasible evaluations (by v_bar) and its hypervolume."""
    feasible = [e for e in done if e.feasible]
    points = np.array([e.objectives(objective) for e in feasible]).reshape(-1, 2)
    front = [feasible[i] for i in non_dominated(points)]
    front.sort(key=lambda e: e.v_bar)
    front_points = np.array([e.objectives(objective) for e in front]).reshape(-1, 2)
    reference = reference_point(front_points)
    return OptimizationResult(done, front, objective, wall, hypervolume(front_points, reference), reference, refined)


def boundary_trials(space: SearchSpace) -> list[dict]:
    """Gaits evaluated first: the four (alpha, omega) corners of the bounds, each at a quarter and three
    quarters of the delta range. The fastest and the cheapest gaits of this model lie on those bounds
    (largest and smallest amplitude and frequency), which a sampler otherwise reaches late."""
    deltas = [space.delta[0] + f * (space.delta[1] - space.delta[0]) for f in (0.25, 0.75)]
    return [{"alpha": a, "omega": w, "delta": d} for a in space.alpha for w in space.omega for d in deltas]


def refine(space: SearchSpace, robot: Robot, objective: str, target_speed: float, done: list[Evaluation],
           run: Callable[[np.ndarray], list[Evaluation]], budget: int = 40) -> Evaluation | None:
    """The cheapest gait with v_bar >= target_speed: from the best such front gait, COBYLA in scaled
    coordinates under the speed constraint (and the others), ``budget`` swims at most."""
    from scipy.optimize import minimize as scipy_minimize  # costly: scipy

    def cost(e: Evaluation) -> float:
        return e.objectives(objective)[1]

    fast_enough = [e for e in done if e.feasible and e.v_bar >= target_speed]
    if not fast_enough:
        return None
    best = min(fast_enough, key=cost)
    lo, hi = space.lower, space.upper
    span = np.where(hi > lo, hi - lo, 1.0)
    cache: dict[tuple, Evaluation] = {}

    def at(z: np.ndarray) -> Evaluation:
        x = np.clip(lo + np.asarray(z) * span, lo, hi)
        key = tuple(np.round(x, 12))
        if key not in cache:
            cache[key] = run(np.array([x]))[0]
        return cache[key]

    def scaled_cost(z):
        e = at(z)
        return cost(e) if e.feasible or not e.error else FAILED_VIOLATION

    constraints = [{"type": "ineq", "fun": lambda z: at(z).v_bar - target_speed},
                   {"type": "ineq", "fun": lambda z: -max(at(z).constraints)}]
    z0 = (np.array([best.params[k] for k in space.names]) - lo) / span
    scipy_minimize(scaled_cost, z0, method="COBYLA", constraints=constraints, bounds=[(0.0, 1.0)] * len(z0),
                   options={"maxiter": budget, "rhobeg": 0.05})
    candidates = [e for e in [best, *cache.values()] if e.feasible and e.v_bar >= target_speed]
    return min(candidates, key=cost)


def choose_best(front: list[Evaluation], refined: Evaluation | None, target_speed: float | None,
                min_speed: float) -> tuple[Evaluation | None, str]:
    """The gait for best.yaml and why: the refined gait for ``--target-speed``; else the least-power gait
    on the front that swims at least ``min_speed`` (so a swim with it reaches its distance in a sensible
    time; the cheapest gait per metre is often one that barely moves); else the fastest on the front."""
    if refined is not None:
        return refined, f"the cheapest gait with v_bar >= {target_speed:g} m/s (--target-speed)"
    fast_enough = [e for e in front if e.v_bar >= min_speed]
    if fast_enough:
        return min(fast_enough, key=lambda e: e.p_avg), f"the least-power gait with v_bar >= {min_speed:.4g} m/s"
    if not front:
        return None, "no feasible gait"
    return max(front, key=lambda e: e.v_bar), f"the fastest gait: none on the front reaches {min_speed:.4g} m/s"


def best_for_speeds(front: list[Evaluation], objective: str, speeds: Sequence[float]) -> list[tuple[float, Evaluation]]:
    """For each target speed, the front gait with v_bar >= it and the lowest second objective."""
    out = []
    for v in speeds:
        ok = [e for e in front if e.v_bar >= v]
        if ok:
            out.append((v, min(ok, key=lambda e: e.objectives(objective)[1])))
    return out


def evaluation_from_row(row: dict, space: SearchSpace) -> Evaluation | None:
    """A study CSV row as an evaluation (for --compare); None when it is not for this search."""
    try:
        params = {"alpha": float(row["alpha"]), "omega": float(row["omega"]), "delta": float(row["delta"])}
        ev = Evaluation(params=params, v_bar=float(row["v_bar"]), p_avg=float(row["p_avg"]),
                        cot=float(row["cot"]) if str(row.get("reached")) == "True" else math.nan,
                        max_joint_angle_deg=float(row.get("max_joint_angle_deg") or math.nan))
    except (KeyError, ValueError):
        return None
    cross = str(row.get("links_cross_at", "nan"))
    ev.links_cross = cross not in ("", "nan", "None") and math.isfinite(float(cross))
    ev.error = str(row.get("error") or "")
    ev.constraints = [V_MIN - ev.v_bar, ev.max_joint_angle_deg - defaults.JOINT_LIMIT_DEG,
                      1.0 if ev.links_cross else -1.0]
    return ev if space.contains(params) else None


def params_file_text(best: Evaluation, family: str, robot: Robot, base_text: str) -> str:
    """A ROS params file that `swim --params-file` and the controller node take as they are: the given
    base file (config/swim.yaml) with the robot and the controller's gait replaced (SI units)."""

    data = yaml.safe_load(base_text) or {}
    common = data.setdefault("/**", {}).setdefault("ros__parameters", {})
    common["preset"] = robot.preset
    if robot.n is not None:
        common["n"] = int(robot.n)
    if robot.current is not None:
        simulator = data.setdefault("simulator", {}).setdefault("ros__parameters", {})
        simulator["current"] = [float(c) for c in robot.current]
    controller = data.setdefault("controller", {}).setdefault("ros__parameters", {})
    controller.update(gait=family, alpha=math.radians(best.params["alpha"]), omega=math.radians(best.params["omega"]),
                      delta=math.radians(best.params["delta"]), gamma=0.0)
    if family == "envelope":
        controller["envelope"] = [best.params["tail"], best.params["head"]]
    else:
        controller.pop("envelope", None)
    header = (f"# snake-optimize: v_bar {best.v_bar:.6g} m/s, P_avg {best.p_avg:.6g} W, COT {best.cot:.6g}; "
              f"alpha {best.params['alpha']:.4g} deg, omega {best.params['omega']:.4g} deg/s, "
              f"delta {best.params['delta']:.4g} deg\n")
    return header + yaml.safe_dump(data, sort_keys=False)


def summary_dict(result: OptimizationResult) -> dict:
    """The result as one JSON-ready dict."""
    return {"front": [e.row() for e in result.front], "hypervolume": result.hypervolume,
            "reference_point": result.reference.tolist(), "evaluations": len(result.evaluations),
            "wall_time": result.wall_time, "objective": result.objective,
            "refined": None if result.refined is None else result.refined.row()}
