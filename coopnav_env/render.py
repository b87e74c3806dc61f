"""Rendering of the environments with matplotlib (imported lazily, Agg off-screen).

A frame shows, for one copy of the env, in the x-y plane:

* the true tracks (solid) and the estimated tracks (dashed) of every vehicle
  over the last :data:`TRAIL_SECONDS` of the episode (an hour: the whole episode of
  every shipped task; kept in a fixed-size :class:`Trail`, so memory does not grow
  with the episode), the current true pose (filled marker) and belief (hollow
  marker),
* the 3-sigma position ellipse of every vehicle's belief,
* the slot's acoustic link CAUV - target FAUV (solid black: the range was
  delivered, dotted grey: attempted but lost or late),
* surfaced vehicles (a large blue ring and "GPS"), vehicles in transit (an
  orange ring),
* the mission time, the estimator and the step reward in the title.

``Renderer("rgb_array")`` returns uint8 (H, W, 3) arrays; ``Renderer("human")``
draws into a pyplot window and returns None. Without a display (a
non-interactive backend) "human" falls back to off-screen drawing with one
warning. :class:`EnvRenderer` is what an env's ``render()`` and ``close()`` call.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

__all__ = ["Renderer", "EnvRenderer", "Trail", "TRAIL_SECONDS", "ellipse_params"]

_NON_INTERACTIVE = {"agg", "pdf", "ps", "svg", "pgf", "cairo", "template"}

#: seconds of track a frame shows: an hour, DeepSurfacing-v1's episode, the longest of the
#: suite (every shipped task's episode is drawn whole; a longer one shows its last hour)
TRAIL_SECONDS = 3600.0


class Trail:
    """The last ``capacity`` true and estimated poses of every vehicle of one env copy.

    A ring buffer allocated once: an episode of any length keeps the same memory
    (``nbytes``), and :meth:`arrays` returns the poses oldest first.

    Parameters
    ----------
    truth0, est0 : ndarray (N, 3)
        The first true pose and belief mean (the episode start).
    capacity : int
        Poses kept per vehicle (>= 1).
    """

    def __init__(self, truth0: np.ndarray, est0: np.ndarray, capacity: int) -> None:
        cap = max(1, int(capacity))
        self._truth = np.empty((cap,) + truth0.shape)
        self._est = np.empty((cap,) + est0.shape)
        self._truth[0], self._est[0] = truth0, est0
        self._next = 1 % cap  # where the next pose goes
        self.count = 1

    @classmethod
    def for_scenario(cls, truth0: np.ndarray, est0: np.ndarray, scenario: Any,
                     seconds: float | None = None) -> Trail:
        """A trail of ``seconds`` (default :data:`TRAIL_SECONDS`) of ``scenario``'s sub-steps
        (no more than its episode)."""
        seconds = TRAIL_SECONDS if seconds is None else seconds
        steps = min(int(round(seconds / scenario.dt)), scenario.n_steps)
        return cls(truth0, est0, steps + 1)

    @property
    def capacity(self) -> int:
        return self._truth.shape[0]

    @property
    def nbytes(self) -> int:
        """Bytes held (fixed at construction)."""
        return self._truth.nbytes + self._est.nbytes

    def add(self, truth: np.ndarray, est: np.ndarray) -> None:
        """Append poses (T, N, 3), true and estimated (the oldest drop out when full)."""
        cap = self.capacity
        T = len(truth)
        if T > cap:
            truth, est, T = truth[-cap:], est[-cap:], cap
        idx = (self._next + np.arange(T)) % cap
        self._truth[idx] = truth
        self._est[idx] = est
        self._next = (self._next + T) % cap
        self.count = min(self.count + T, cap)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept poses, true and estimated (count, N, 3), oldest first (copies)."""
        idx = (self._next - self.count + np.arange(self.count)) % self.capacity
        return self._truth[idx], self._est[idx]


def ellipse_params(cov2: np.ndarray, nsigma: float = 3.0) -> tuple[float, float, float]:
    """Width, height (full axes, m) and angle (deg) of the ``nsigma`` ellipse of a 2x2 cov."""
    c = 0.5 * (cov2 + cov2.T)
    w, v = np.linalg.eigh(c)
    w = np.maximum(w, 0.0)
    angle = float(np.degrees(np.arctan2(v[1, 1], v[0, 1])))
    return 2 * nsigma * float(np.sqrt(w[1])), 2 * nsigma * float(np.sqrt(w[0])), angle


class Renderer:
    """Draws env frames (see the module docstring).

    Parameters
    ----------
    mode : "rgb_array" or "human"
    fps : frames per second in human mode (pause between frames)
    size : figure size in pixels (square)
    """

    def __init__(self, mode: str, fps: float = 4.0, size: int = 480) -> None:
        if mode not in ("rgb_array", "human"):
            raise ValueError(f"mode must be 'rgb_array' or 'human', got {mode!r}")
        self.mode = mode
        self.fps = float(fps)
        self.size = int(size)
        self._fig = None
        self._plt = None
        self._interactive = False

    @property
    def figure(self):
        """The matplotlib figure of the last frame (None before the first draw)."""
        return self._fig

    def __getstate__(self) -> dict[str, Any]:
        # a pickled env carries no figure or window: the copy draws a new one
        return {**self.__dict__, "_fig": None, "_plt": None, "_interactive": False}

    # ------------------------------------------------------------------
    def _figure(self):
        if self._fig is not None:
            return self._fig
        dpi = 80
        inches = self.size / dpi
        if self.mode == "human":
            import matplotlib.pyplot as plt

            backend = str(plt.get_backend()).lower()
            self._interactive = backend not in _NON_INTERACTIVE and "inline" not in backend
            if not self._interactive:
                warnings.warn(f"render_mode='human' but matplotlib's backend {backend!r} cannot "
                              f"open a window (no display?): frames are drawn off-screen",
                              RuntimeWarning, stacklevel=3)
                self._fig = self._agg_figure(inches, dpi)
            else:
                plt.ion()
                self._plt = plt
                self._fig = plt.figure(figsize=(inches, inches), dpi=dpi)
        else:
            self._fig = self._agg_figure(inches, dpi)
        return self._fig

    @staticmethod
    def _agg_figure(inches: float, dpi: int):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        fig = Figure(figsize=(inches, inches), dpi=dpi)
        FigureCanvasAgg(fig)
        return fig

    def draw(self, frame: dict[str, Any]) -> np.ndarray | None:
        """Draw one frame; rgb_array: return it as uint8 (H, W, 3), human: None."""
        from matplotlib.patches import Ellipse

        fig = self._figure()
        fig.clf()
        ax = fig.add_subplot(1, 1, 1)
        truth, est = frame["truth"], frame["est"]
        mean, cov = frame["mean"], frame["cov"]
        N = truth.shape[1]
        colors = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                  "#bcbd22", "#17becf", "#ff7f0e"]
        for v in range(N):
            c = colors[v % len(colors)]
            label = "CAUV" if v == 0 else f"FAUV{v}"
            ax.plot(truth[:, v, 0], truth[:, v, 1], "-", color=c, lw=1.4, label=f"{label} true")
            ax.plot(est[:, v, 0], est[:, v, 1], "--", color=c, lw=1.0, alpha=0.8,
                    label=f"{label} estimate" if v == 0 else None)
            ax.plot(truth[-1, v, 0], truth[-1, v, 1], "o", color=c, ms=6)
            ax.plot(mean[v, 0], mean[v, 1], "o", mfc="none", mec=c, ms=8)
            w, h, ang = ellipse_params(cov[v, :2, :2])
            if w > 0 or h > 0:
                ax.add_patch(Ellipse((mean[v, 0], mean[v, 1]), w, h, angle=ang, fill=False,
                                     ec=c, lw=0.9, alpha=0.9))
            if frame["surfaced"][v]:
                ax.plot(truth[-1, v, 0], truth[-1, v, 1], "o", mfc="none", mec="#0050ff",
                        ms=16, mew=2)
                ax.annotate("GPS", (truth[-1, v, 0], truth[-1, v, 1]), xytext=(8, 8),
                            textcoords="offset points", fontsize=8, color="#0050ff")
            elif frame["transit"][v]:
                ax.plot(truth[-1, v, 0], truth[-1, v, 1], "o", mfc="none", mec="#ff9900",
                        ms=14, mew=1.5)
        tgt = frame["target"]
        if tgt > 0:
            p0, p1 = truth[-1, 0], truth[-1, tgt]
            style = dict(color="k", lw=2.0, ls="-", label="range (delivered)") \
                if frame["delivered"] else dict(color="0.4", lw=1.5, ls=":", label="range (lost)")
            ax.plot([p0[0], p1[0]], [p0[1], p1[1]], **style)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_title(f"t = {frame['t']:.0f} s  step {frame['step']}  {frame['estimator']}  "
                     f"r = {frame['reward']:.2f}", fontsize=9)
        # below the axes, never over a track (the CAUV's starts near the upper right)
        ax.legend(fontsize=6, loc="upper center", bbox_to_anchor=(0.5, -0.11), ncol=4,
                  frameon=False)
        fig.subplots_adjust(left=0.13, right=0.97, top=0.93, bottom=0.24)
        if self.mode == "human" and self._interactive:
            fig.canvas.draw_idle()
            self._plt.pause(1.0 / self.fps)
            return None
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        return img if self.mode == "rgb_array" else None

    def close(self) -> None:
        if self._fig is not None and self._plt is not None:
            self._plt.close(self._fig)
        self._fig = None


class EnvRenderer:
    """What an env's ``render()`` and ``close()`` call: draws copy 0 of the env's
    :class:`~coopnav_env.core.Core` (its :meth:`~coopnav_env.core.Core.frame`), with a
    :class:`Renderer` made at the first frame.

    Parameters
    ----------
    mode : None, "rgb_array" or "human"
        The env's ``render_mode`` (None: ``render`` warns and returns None).
    fps : float
        The env's ``metadata["render_fps"]``.
    how_to : str
        Finishes the warning given without a render mode (where to pass it).
    """

    def __init__(self, mode: str | None, fps: float, how_to: str = "") -> None:
        self.mode, self.fps, self.how_to = mode, float(fps), how_to
        #: the Renderer (None until the first frame and after ``close``)
        self.renderer: Renderer | None = None

    def render(self, core: Any) -> np.ndarray | None:
        """The frame of ``core``'s copy 0: uint8 (H, W, 3) in rgb_array mode, else None."""
        if self.mode is None:
            from gymnasium import logger

            logger.warn("render() called without a render_mode; pass render_mode='rgb_array' "
                        f"or 'human'{self.how_to}")
            return None
        if core.world is None:
            raise RuntimeError("call reset() before render()")
        if self.renderer is None:
            self.renderer = Renderer(self.mode, fps=self.fps)
        return self.renderer.draw(core.frame(0))

    def close(self) -> None:
        """Release the renderer (a window in human mode)."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
