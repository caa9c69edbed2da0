"""ament_python package ``underwater_snake``: buildable with colcon (``ros2 run``) and pip."""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE = "underwater_snake"
HERE = Path(__file__).resolve().parent


def config_files() -> list[tuple[str, list[str]]]:
    """config/ and its subfolders, installed under share/underwater_snake/config."""
    out = []
    for folder in sorted({p.parent for p in (HERE / "config").rglob("*.yaml")}):
        rel = folder.relative_to(HERE)
        files = sorted(str(p.relative_to(HERE)) for p in folder.glob("*.yaml"))
        out.append((f"share/{PACKAGE}/{rel.as_posix()}", files))
    return out


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["snake_sim*", "snake_control*", "snake_energy*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *config_files(),
    ],
    install_requires=["setuptools", "numpy", "scipy", "pyyaml"],
    zip_safe=True,
    maintainer="underwater_snake maintainers",
    maintainer_email="dev@underwater-snake.local",
    description="Underwater snake robot: simulator, gait + PD controller, energy monitor (ROS 2 Jazzy)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "snake-swim = snake_energy.experiments.swim_cli:main",
            "simulator = snake_sim.ros.simulator_node:main",
            "controller = snake_control.ros.controller_node:main",
            "guidance = snake_control.ros.guidance_node:main",
            "energy_monitor = snake_energy.ros.monitor_node:main",
            "swim = snake_energy.launch.cli:main",
            "composed = snake_energy.launch.ros.composed:main",
            "recorder = snake_sim.bag.ros.recorder_node:main",
            "player = snake_sim.bag.ros.player_node:main",
            "snake-bag = snake_energy.analysis.bag_cli:main",
            "snake-study = snake_energy.experiments.study.cli:main",
            "snake-optimize = snake_energy.experiments.optimize_cli:main",
        ],
    },
)
