"""The project's structure as tests: one direction of dependencies, ROS-free cores, defaults in one place."""

import ast
import subprocess
import sys
from dataclasses import fields
from pathlib import Path

import pytest
import yaml

from snake_sim import defaults
from snake_sim.engine.simulator_config import SimulatorConfig

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("snake_sim", "snake_control", "snake_energy")
LAYER = {"snake_sim": 0, "snake_control": 1, "snake_energy": 2}  # docs/architecture.md


def absolute_imports(path: Path) -> list[str]:
    """The modules a module imports by absolute name anywhere (also inside functions)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append(node.module)
    return found


def imported_packages(path: Path) -> set[str]:
    """The project packages a module imports anywhere (also inside functions)."""
    return {name.split(".")[0] for name in absolute_imports(path) if name.split(".")[0] in PACKAGES}


def package_graph() -> dict[str, dict[str, list[str]]]:
    """package -> imported package -> the modules that import it."""
    graph: dict[str, dict[str, list[str]]] = {p: {} for p in PACKAGES}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            for other in imported_packages(path) - {package}:
                graph[package].setdefault(other, []).append(str(path.relative_to(ROOT)))
    return graph


def test_the_three_packages_import_each_other_in_one_direction_only():
    graph = package_graph()

    def reaches(start: str, goal: str, seen: frozenset = frozenset()) -> bool:
        return any(nxt == goal or (nxt not in seen and reaches(nxt, goal, seen | {nxt})) for nxt in graph[start])

    cycles = [p for p in PACKAGES if reaches(p, p)]
    assert not cycles, f"import cycle through {cycles}: {graph}"
    upward = {(a, b): mods for a, deps in graph.items() for b, mods in deps.items() if LAYER[b] > LAYER[a]}
    assert not upward, f"a lower layer imports a higher one: {upward}"


def test_the_cycle_check_finds_a_cycle(tmp_path, monkeypatch):
    for package, imports in (("snake_sim", "snake_control.gait"), ("snake_control", "snake_sim.physics.model"),
                             ("snake_energy", "snake_sim.physics.model")):
        (tmp_path / package).mkdir()
        (tmp_path / package / "m.py").write_text(f"import {imports}\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    graph = package_graph()
    assert graph["snake_sim"] == {"snake_control": ["snake_sim/m.py"]}
    assert "snake_sim" in graph["snake_control"]


def run_isolated(code: str) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


ROS_FOLDER = "ros"  # docs/architecture.md: only modules in a folder of this name may import rclpy
ROS_PACKAGES = ("rclpy", "rosidl_runtime_py", "rosgraph_msgs", "sensor_msgs", "std_msgs", "geometry_msgs",
                "nav_msgs", "visualization_msgs", "diagnostic_msgs", "tf2_msgs", "rosbag2_interfaces",
                "rcl_interfaces", "builtin_interfaces", "std_srvs")


def in_ros_folder(path: Path) -> bool:
    return ROS_FOLDER in path.relative_to(ROOT).parts[:-1]


def module_files() -> list[Path]:
    return [path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))]


def project_modules() -> list[str]:
    """Every module outside a ``ros`` folder: the ROS-free cores."""
    names = []
    for path in module_files():
        if in_ros_folder(path):
            continue
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        names.append(module.removesuffix(".__init__"))
    return sorted({m for m in names if not m.endswith("__main__")})


def ros_imports(path: Path) -> list[str]:
    """The ROS packages a module imports anywhere (also inside functions)."""
    return [name for name in absolute_imports(path) if name.split(".")[0] in ROS_PACKAGES]


def test_only_modules_in_a_ros_folder_import_ros():
    offenders = {str(p.relative_to(ROOT)): ros_imports(p) for p in module_files()
                 if not in_ros_folder(p) and ros_imports(p)}
    assert not offenders, f"ROS imported outside a ros/ folder: {offenders}"
    nodes = [p for p in module_files() if p.stem.endswith("_node")]
    assert nodes and all(in_ros_folder(p) for p in nodes), [str(p) for p in nodes if not in_ros_folder(p)]


def test_the_folder_rule_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    (tmp_path / "snake_sim" / "ros").mkdir(parents=True)
    core, glue = tmp_path / "snake_sim" / "core.py", tmp_path / "snake_sim" / "ros" / "glue.py"
    core.write_text("def f():\n    from rclpy.node import Node\n")
    glue.write_text("import rclpy\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    assert ros_imports(core) == ["rclpy.node"] and not in_ros_folder(core) and in_ros_folder(glue)


def test_every_module_outside_a_ros_folder_is_a_core():
    cores = project_modules()
    assert "snake_sim.engine.session" in cores and "snake_energy.launch.plan" in cores and "snake_sim.topics" in cores
    assert not any(m.endswith("_node") or ".ros." in m for m in cores)


@pytest.mark.slow
def test_the_ros_free_cores_do_not_load_rclpy():
    modules = project_modules()
    code = (f"import importlib, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py')))")
    assert run_isolated(code) == "[]"


def module_graph() -> dict[str, set[str]]:
    """module -> the project modules it imports at module level (the imports that run on import)."""
    graph: dict[str, set[str]] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            module = ".".join(parts).removesuffix(".__init__")
            own_package = ".".join(parts[:-1])
            deps = set()
            for node in ast.parse(path.read_text()).body:
                if isinstance(node, ast.ImportFrom):
                    base = node.module or ""
                    if node.level:
                        anchor = own_package.split(".")[: len(own_package.split(".")) - node.level + 1]
                        base = ".".join(anchor + ([base] if base else []))
                    deps |= {base} | {f"{base}.{a.name}" for a in node.names}
                elif isinstance(node, ast.Import):
                    deps |= {a.name for a in node.names}
            graph[module] = {d for d in deps if d.split(".")[0] in PACKAGES}
    return {m: {d for d in deps if d in graph and d != m} for m, deps in graph.items()}


def test_no_two_modules_import_each_other():
    graph = module_graph()

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            for nxt in graph[todo.pop()]:
                if nxt == goal:
                    return True
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return False

    circles = sorted(m for m in graph if reaches(m, m) and not m.endswith(("snake_sim", "snake_control",
                                                                           "snake_energy")))
    assert not circles, f"import circles through {circles}"


def test_swim_yaml_agrees_with_the_defaults():
    data = yaml.safe_load((ROOT / "config" / "swim.yaml").read_text())
    common = data["/**"]["ros__parameters"]
    assert common == {"preset": defaults.PRESET, "n": defaults.N_LINKS}
    controller = data["controller"]["ros__parameters"]
    expected = {"gait": defaults.GAIT, "alpha": defaults.ALPHA, "omega": defaults.OMEGA, "delta": defaults.DELTA,
                "gamma": defaults.GAMMA, "kp": defaults.KP, "kd": defaults.KD, "feedforward": defaults.FEEDFORWARD,
                "reference_decimation": defaults.TOPIC_DECIMATION}
    assert controller.keys() == expected.keys()
    for key, value in expected.items():
        assert controller[key] == (value if isinstance(value, str) else pytest.approx(value, rel=1e-15)), key
    simulator = data["simulator"]["ros__parameters"]
    config_defaults = {f.name: f.default for f in fields(SimulatorConfig)}
    for key, value in simulator.items():
        expected_value = config_defaults[key]
        assert value == (list(expected_value) if isinstance(expected_value, tuple) else expected_value), key


def test_the_circle_check_finds_a_circle(tmp_path, monkeypatch):
    for package in PACKAGES:
        (tmp_path / package).mkdir()
    (tmp_path / "snake_sim" / "a.py").write_text("from .b import X\n")
    (tmp_path / "snake_sim" / "b.py").write_text("def f():\n    from . import a\nfrom snake_sim import a\n")
    (tmp_path / "snake_sim" / "c.py").write_text("def f():\n    from .a import g\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    graph = module_graph()
    assert graph["snake_sim.a"] == {"snake_sim.b"} and graph["snake_sim.b"] == {"snake_sim.a"}
    assert graph["snake_sim.c"] == set()  # an import inside a function runs later: no circle at import


def test_each_xdist_worker_takes_its_own_ros_domains(monkeypatch):
    """ROS tests run on both workers at once: their domain ids never meet, and stay valid ids."""
    from support.domains import worker_domain

    taken = {}
    for worker in ("gw0", "gw1"):
        monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
        monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
        taken[worker] = {worker_domain(first, serial) for first in (1, 101) for serial in range(300)}
    assert not taken["gw0"] & taken["gw1"]
    assert all(1 <= d <= 200 for d in taken["gw0"] | taken["gw1"]) and len(taken["gw0"]) == 100
