"""Frames and plots of an episode: the BEV with the MPPI prediction, lane/speed over time."""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mpcbuilder.driving.envs.episode import EpisodeLog
from mpcbuilder.driving.envs.highway import PixelTransform

_STATUS_COLOUR = {
    "feasible": (40, 160, 40),
    "assisted": (230, 150, 0),
    "rejected": (210, 30, 30),
    "infeasible": (120, 60, 170),
}


def annotate(
    frame: np.ndarray,
    transform: PixelTransform,
    path: np.ndarray | None,
    lines: Sequence[str],
    status: str = "feasible",
) -> np.ndarray:
    """Draw the predicted ego path (world ``(N+1, 2)``) and a text box on a BEV frame."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(frame))
    draw = ImageDraw.Draw(img)
    colour = _STATUS_COLOUR.get(status, (255, 255, 255))
    if path is not None and len(path) > 1:
        px = transform(np.asarray(path, float))
        draw.line([tuple(p) for p in px], fill=colour, width=3)
        for p in px[::4]:
            draw.ellipse([p[0] - 2, p[1] - 2, p[0] + 2, p[1] + 2], fill=colour)
    # The text goes below the road (3 lanes span the middle of the default 200 px frame).
    box_h = 12 * len(lines) + 6
    top = max(0, img.height - box_h - 2)
    draw.rectangle([4, top, 400, top + box_h], fill=(0, 0, 0))
    for i, text in enumerate(lines):
        draw.text((8, top + 3 + 12 * i), text, fill=colour if i == 0 else (255, 255, 255))
    return np.asarray(img)


def frame_lines(obs: Any, report: Any, log: EpisodeLog) -> list[str]:
    """A frame's text box: the switcher's status (and iOCP count), time, speed and lane,
    the command and task, the target, the violated constraint and the planner's reason."""
    last = log.decisions[-1] if log.decisions else None
    lines = [
        f"{report.status.value.upper()}"
        + (f"  iOCP step {report.iocp_steps}" if report.iocp_steps else ""),
        f"t={obs.time:5.2f}s  v={obs.ego[3]:5.2f} m/s  lane {obs.ego_lane}",
        f"command {log.command[-1]}  task: {report.task.describe()}",
        f"target: {report.target.describe()}",
    ]
    if report.violation is not None:
        lines.append(report.violation.describe()[:52])
    if last is not None and last.rationale:
        lines.append(last.rationale[:52])
    return lines


class FrameRecorder:
    """An ``on_step`` hook of :func:`~mpcbuilder.driving.envs.episode.run_episode` that
    renders every ``every``-th control step, annotated (:func:`annotate`).

    Args:
      every: render every n-th control step.
      last_seconds: keep only the frames of the episode's last ``last_seconds`` (None:
        all), so that the end of a long episode (a collision) is recorded without
        holding every frame.

    The adapter must render (``HighwayConfig(render=True)``); its control period sets
    how many frames ``last_seconds`` keeps and the animation's frame rate.
    """

    def __init__(self, every: int = 2, last_seconds: float | None = None):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        if last_seconds is not None and not last_seconds > 0:
            raise ValueError(f"last_seconds must be > 0 or None, got {last_seconds}")
        self.every = every
        self.last_seconds = last_seconds
        self.dt: float | None = None  # the adapter's, at the first step
        self.frames: deque[np.ndarray] = deque()

    def __call__(self, adapter: Any, obs: Any, report: Any, log: EpisodeLog) -> None:
        if self.dt is None:
            self.dt = adapter.dt
            if self.last_seconds is not None:
                keep = max(1, round(self.last_seconds / (self.dt * self.every)))
                self.frames = deque(self.frames, maxlen=keep)
        if report is None or (len(log.u) - 1) % self.every:
            return
        # The path was predicted from the state before this step; the frame is after it.
        self.frames.append(
            annotate(
                adapter.render(),
                adapter.pixel_transform(),
                report.path,
                frame_lines(obs, report, log),
                report.status.value,
            )
        )

    def write(self, path: Path) -> Path | None:
        """Write the frames kept as an animation at real time; None when there are none."""
        if not self.frames or self.dt is None:
            return None
        return write_animation(list(self.frames), path, fps=1.0 / (self.dt * self.every))


def write_animation(frames: Sequence[np.ndarray], path: Path, fps: float) -> Path:
    """Write frames as MP4 when an ffmpeg plugin is available, else as a GIF."""
    import imageio.v2 as imageio

    path = Path(path)
    if path.suffix == ".mp4":
        try:
            imageio.mimsave(path, list(frames), fps=fps)
            return path
        except Exception:  # no ffmpeg backend: fall back to GIF, and say so via the suffix
            path = path.with_suffix(".gif")
    imageio.mimsave(path, list(frames), duration=1000.0 / fps, loop=0)
    return path


def plot_episode(log: EpisodeLog, lane_centers: np.ndarray, path: Path, title: str = "") -> Path:
    """Lane position and speed over time, with planner decisions and switcher states."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arr = log.arrays()
    t = arr["t"]
    ego = arr["ego"]
    fig, (ax_y, ax_v) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for c in lane_centers:
        ax_y.axhline(c, color="0.85", lw=1, zorder=0)
    ax_y.plot(t, ego[:, 1], color="k", lw=1.5, label="ego y")
    n = len(arr["status"])
    st = arr["status"]
    for code, name in ((1, "assisted"), (2, "rejected"), (3, "infeasible")):
        mask = st == code
        if mask.any():
            ax_y.scatter(
                t[:n][mask],
                ego[:n, 1][mask],
                s=6,
                color=np.array(_STATUS_COLOUR[name]) / 255,
                label=f"switcher: {name}",
                zorder=3,
            )
    for d in log.decisions:
        if d.command != "IDLE":
            ax_y.axvline(
                d.time,
                color="tab:blue" if not d.unsafe_at_decision else "tab:red",
                lw=0.8,
                ls="--",
                alpha=0.7,
            )
            ax_y.text(
                d.time,
                lane_centers[-1] + 1.2,
                d.command.replace("LANE_", ""),
                fontsize=6,
                rotation=90,
                va="bottom",
                ha="center",
            )
    ax_y.set_ylabel("y [m] (lane 0 on top)")
    ax_y.invert_yaxis()
    ax_y.legend(loc="lower right", fontsize=7)
    ax_v.plot(t, ego[:, 3], color="tab:green", lw=1.5)
    ax_v.set_ylabel("speed [m/s]")
    ax_v.set_xlabel("time [s]   (dashed: lane-change decisions; red = unsafe at decision)")
    ax_y.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
