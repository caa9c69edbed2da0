"""ament_python package ``underwater_snake``: buildable with colcon (``ros2 run``) and pip."""

from pathlib import Path

from setuptools import setup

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
    packages=["snake_sim", "snake_sim.bag", "snake_control", "snake_energy", "snake_energy.launch",
              "snake_energy.study"],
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
            "snake-swim = snake_energy.swim_cli:main",
            "simulator = snake_sim.simulator_node:main",
            "controller = snake_control.controller_node:main",
            "guidance = snake_control.guidance_node:main",
            "energy_monitor = snake_energy.monitor_node:main",
            "swim = snake_energy.launch.cli:main",
            "composed = snake_energy.composed:main",
            "recorder = snake_sim.bag.recorder_node:main",
            "player = snake_sim.bag.player_node:main",
            "snake-bag = snake_energy.bag_cli:main",
            "snake-study = snake_energy.study.cli:main",
            "snake-optimize = snake_energy.optimize_cli:main",
        ],
    },
)
