"""The bag analysis' pictures: joint angles, the CM path, power and energy, path following, and an
animation of the swim (matplotlib)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib import animation  # noqa: E402

from snake_energy.analysis.reading import AnalysisError  # noqa: E402
from snake_sim.cli.json_output import per_cycle  # noqa: E402

ANIMATION_FRAMES = 200  # robot outlines in an animation (10 s at ANIMATION_FPS)
ANIMATION_FPS = 20


def plot(data: dict, out: Path) -> list[Path]:

    """Joint angles with their references, the CM path, power and energy (and path following) as PNGs."""
    s = data["series"]
    written = []
    t, phi = s["phi"].arrays()
    fig, ax = plt.subplots(figsize=(9, 4))
    joints = range(0, phi.shape[1], max(1, phi.shape[1] // 3))
    tr, ref = s["phi_ref"].arrays()
    for j in joints:
        (line,) = ax.plot(t, np.degrees(phi[:, j]), label=f"joint {j + 1}")
        if len(tr):
            ax.plot(tr, np.degrees(ref[:, j]), "--", color=line.get_color(), label=f"joint {j + 1} reference")
    ax.set(xlabel="t [s]", ylabel="phi [deg]", title="Joint angles and references")
    ax.legend(fontsize=7, ncol=2)
    written.append(_save(fig, out / "joint_angles.png"))

    fig, ax = plt.subplots(figsize=(7, 5))
    to, xy = s["odom"].arrays()
    if len(to):
        ax.plot(xy[:, 0], xy[:, 1], "k-", lw=1, label="CM path")
    links = data["links"]
    for k in np.linspace(0, len(links) - 1, min(6, len(links))).astype(int) if links else []:
        tl, pts = links[k]
        ax.plot(pts[:, 0], pts[:, 1], "o-", ms=3, label=f"robot at t = {tl:.1f} s")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Centre-of-mass path", aspect="equal")
    ax.legend(fontsize=7)
    written.append(_save(fig, out / "path.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    tp, power = s["power"].arrays()
    te, energy = s["energy"].arrays()
    a1.plot(tp, power[:, 0], lw=0.6)
    a1.set(ylabel="joint power [W]", title="Instantaneous power and cumulative energy")
    a2.plot(te, energy[:, 0])
    a2.set(xlabel="t [s]", ylabel="energy [J]")
    written.append(_save(fig, out / "power_energy.png"))

    if data.get("guidance") is not None and data["guidance"].t:
        written.append(plot_path_following(data, out))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    tv, v = s["v"].arrays()
    if len(tv):
        ax.plot(tv, v[:, 0])
    ax.set(xlabel="t [s]", ylabel="forward velocity [m/s]", title="Forward velocity (eq. 3)")
    written.append(_save(fig, out / "forward_velocity.png"))
    return written


def plot_path_following(data: dict, out: Path) -> Path:
    """The CM path against the waypoints, and the cross-track error over time (a --path swim)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    to, xy = data["series"]["odom"].arrays()
    if data.get("waypoints"):
        w = np.asarray(data["waypoints"], float)
        a1.plot(w[:, 0], w[:, 1], "k--", lw=1, label="path")
        a1.plot(w[:, 0], w[:, 1], "ks", ms=5)
    if len(to):
        a1.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", label="CM")
    a1.set(xlabel="x [m]", ylabel="y [m]", title="Path following", aspect="equal")
    a1.legend(fontsize=7)
    tg, y = data["guidance"].arrays()
    a2.plot(tg, y[:, 0])
    a2.axhline(0.0, color="k", lw=0.5)
    a2.set(xlabel="t [s]", ylabel="cross-track error [m]", title="Cross-track error")
    return _save(fig, out / "path_following.png")


def animate(data: dict, path: Path, fps: int = ANIMATION_FPS) -> Path:
    """The swim as a GIF (Pillow) or MP4 (ffmpeg from imageio-ffmpeg): the links at each kept instant,
    the CM path so far, time and the running P_avg in the frame."""

    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnalysisError(f"--animate {path}: give a .gif or .mp4 file")
    links = data["links"]
    if len(links) < 2:
        raise AnalysisError("the bag has no /snake/links to animate (record it, as swim does)")
    s = data["series"]
    to, xy = s["odom"].arrays()
    tp, p_avg = s["p_avg"].arrays()
    pts = np.concatenate([p for _, p in links] + ([xy] if len(to) else []))
    margin = 0.1 * max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 0.1)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.set(xlim=(pts[:, 0].min() - margin, pts[:, 0].max() + margin),
           ylim=(pts[:, 1].min() - margin, pts[:, 1].max() + margin), xlabel="x [m]", ylabel="y [m]",
           aspect="equal", title="Swim")
    (path_line,) = ax.plot([], [], "k-", lw=1, label="CM path")
    (body,) = ax.plot([], [], "o-", ms=3, color="tab:blue", label="links")
    label = ax.text(0.02, 0.96, "", transform=ax.transAxes, va="top", family="monospace")
    ax.legend(loc="lower right", fontsize=7)

    def frame(k: int):
        t, joints = links[k]
        body.set_data(joints[:, 0], joints[:, 1])
        shown = to <= t
        path_line.set_data(xy[shown, 0], xy[shown, 1]) if len(to) else None
        power = float(np.interp(t, tp, p_avg[:, 0])) if len(tp) else math.nan
        label.set_text(f"t = {t:7.2f} s\nP_avg = {per_cycle(power, '.4g', 'W', None)}")
        return body, path_line, label

    movie = animation.FuncAnimation(fig, frame, frames=len(links), blit=True)
    writer: animation.AbstractMovieWriter
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        import imageio_ffmpeg  # costly: ffmpeg

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        movie.save(str(path), writer=writer, dpi=90)
    except (OSError, RuntimeError, ValueError) as exc:
        raise AnalysisError(f"cannot write {path}: {exc}") from None
    finally:
        plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
