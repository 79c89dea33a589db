"""Drawing the Capri arm: a pure-numpy rasteriser for ``rgb_array`` and a matplotlib viewer.

Top view of the planar arm (no gravity): link 1 from the base at angle p11, link 2 from the
elbow at its absolute angle p12, the motor-2 pulley on the joint-1 axis with a red marker at
p22 (a thin blue marker at p12 beside it shows the elastic deflection p12 - p22), the desired
arm (p11d, p12d) as a pale ghost, and a progress bar of the episode time at the bottom.
"""

from __future__ import annotations

import logging
import math
import time

import numpy as np

__all__ = ["ArmRenderer", "HumanViewer", "LINK2_LENGTH"]

LINK2_LENGTH = 0.27
"""Drawn length of link 2 (m; the paper's text gives link lengths 0.16 and 0.27 m)."""

_NON_INTERACTIVE = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")
"""matplotlib backends that draw to files only: a 'human' viewer on them shows nothing."""

_BG = np.array([246, 246, 242], dtype=np.float32)
_LINK1 = np.array([60, 60, 70], dtype=np.float32)
_LINK2 = np.array([40, 110, 190], dtype=np.float32)
_GHOST = np.array([150, 200, 150], dtype=np.float32)
_PULLEY = np.array([200, 200, 200], dtype=np.float32)
_P22 = np.array([210, 40, 40], dtype=np.float32)
_JOINT = np.array([20, 20, 20], dtype=np.float32)


class ArmRenderer:
    """Frames of the arm as (size, size, 3) uint8 arrays.

    Parameters
    ----------
    l1
        Link-1 length (m).
    l2
        Link-2 length (m).
    size
        Image side (px).
    """

    def __init__(self, l1: float, l2: float = LINK2_LENGTH, size: int = 400):
        self.l1, self.l2, self.size = float(l1), float(l2), int(size)
        self.scale = 0.45 * self.size / (self.l1 + self.l2)  # px per m
        yy, xx = np.mgrid[0:self.size, 0:self.size].astype(np.float32)
        self._xx, self._yy = xx, yy

    def _px(self, x: float, y: float) -> tuple[float, float]:
        c = 0.5 * self.size
        return c + self.scale * x, c - self.scale * y

    def _blend(self, img: np.ndarray, sl: tuple[slice, slice], alpha: np.ndarray, color: np.ndarray,
               opacity: float = 1.0) -> None:
        a = (opacity * alpha)[..., None]
        img[sl] = img[sl] * (1.0 - a) + color * a

    def _box(self, x0: float, y0: float, x1: float, y1: float, pad: float) -> tuple[slice, slice]:
        lo_x, hi_x = max(int(min(x0, x1) - pad), 0), min(int(max(x0, x1) + pad) + 2, self.size)
        lo_y, hi_y = max(int(min(y0, y1) - pad), 0), min(int(max(y0, y1) + pad) + 2, self.size)
        return slice(lo_y, max(hi_y, lo_y)), slice(lo_x, max(hi_x, lo_x))

    def _segment(self, img: np.ndarray, a: tuple[float, float], b: tuple[float, float], width: float,
                 color: np.ndarray, opacity: float = 1.0) -> None:
        sl = self._box(a[0], a[1], b[0], b[1], width)
        px, py = self._xx[sl] - a[0], self._yy[sl] - a[1]
        dx, dy = b[0] - a[0], b[1] - a[1]
        t = np.clip((px * dx + py * dy) / max(dx * dx + dy * dy, 1e-9), 0.0, 1.0)
        d = np.hypot(px - t * dx, py - t * dy)
        self._blend(img, sl, np.clip(0.5 * width + 0.5 - d, 0.0, 1.0), color, opacity)

    def _disc(self, img: np.ndarray, c: tuple[float, float], radius: float, color: np.ndarray,
              opacity: float = 1.0) -> None:
        sl = self._box(c[0], c[1], c[0], c[1], radius + 1)
        d = np.hypot(self._xx[sl] - c[0], self._yy[sl] - c[1])
        self._blend(img, sl, np.clip(radius + 0.5 - d, 0.0, 1.0), color, opacity)

    def _arm(self, img: np.ndarray, p11: float, p12: float, width: float, c1: np.ndarray,
             c2: np.ndarray, opacity: float) -> None:
        base = self._px(0.0, 0.0)
        ex, ey = self.l1 * math.cos(p11), self.l1 * math.sin(p11)
        elbow = self._px(ex, ey)
        tip = self._px(ex + self.l2 * math.cos(p12), ey + self.l2 * math.sin(p12))
        self._segment(img, base, elbow, width, c1, opacity)
        self._segment(img, elbow, tip, width, c2, opacity)
        self._disc(img, elbow, 0.35 * width, _JOINT, opacity)

    def frame(self, x: np.ndarray, ref: np.ndarray, t: float = 0.0, T: float = 1.0) -> np.ndarray:
        """Draw the state x = [p11, p12, p22, ...] (rad) and the desired angles ref.

        Parameters
        ----------
        x
            State (at least the three angles, rad).
        ref
            (2, >=1) reference block; ``ref[j, 0]`` are p11d, p12d (rad).
        t, T
            Episode time and length (s) for the progress bar.

        Returns
        -------
        numpy.ndarray
            (size, size, 3) uint8 RGB image.
        """
        img = np.empty((self.size, self.size, 3), dtype=np.float32)
        img[:] = _BG
        s = self.size
        w = max(3.0, 0.02 * s)
        base = self._px(0.0, 0.0)
        r_pulley = 0.09 * self.scale * (self.l1 + self.l2)
        self._disc(img, base, r_pulley, _PULLEY)
        p11, p12, p22 = (float(v) if math.isfinite(v) else 0.0 for v in np.asarray(x, float)[:3])
        for angle, color, width in ((p12, _LINK2, 0.3 * w), (p22, _P22, 0.5 * w)):
            tip = (base[0] + r_pulley * math.cos(angle), base[1] - r_pulley * math.sin(angle))
            self._segment(img, base, tip, width, color)
        self._arm(img, float(ref[0, 0]), float(ref[1, 0]), w, _GHOST, _GHOST, 0.6)
        self._arm(img, p11, p12, w, _LINK1, _LINK2, 1.0)
        self._disc(img, base, 0.35 * w, _JOINT)
        frac = min(max(t / T, 0.0), 1.0) if T > 0 else 0.0
        y_bar = s - 0.03 * s
        self._segment(img, (0.05 * s, y_bar), (0.95 * s, y_bar), 0.012 * s, _PULLEY)
        self._segment(img, (0.05 * s, y_bar), (0.05 * s + 0.9 * s * frac, y_bar), 0.012 * s, _LINK2)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)


_LOG = logging.getLogger("capri_gym.env")
_SAID_NO_WINDOW = False


def _say_no_window(backend: str) -> None:
    """Say once per process that 'human' rendering shows nothing on this backend (a log record,
    not a Python warning: Gymnasium's ``check_env`` opens every declared render mode)."""
    global _SAID_NO_WINDOW
    _SAID_NO_WINDOW = True
    _LOG.warning("render_mode='human' opens no window: matplotlib's backend is %r (no display found; "
                 "set DISPLAY or MPLBACKEND to an interactive backend such as TkAgg), or use "
                 "render_mode='rgb_array' for frames", backend)


class HumanViewer:
    """A matplotlib window showing frames at (at most) ``fps`` frames per second."""

    def __init__(self, fps: int):
        import matplotlib.pyplot as plt

        backend = str(plt.get_backend())
        if backend.lower() in _NON_INTERACTIVE and not _SAID_NO_WINDOW:
            _say_no_window(backend)
        self._plt, self.fps = plt, fps
        self._fig = self._im = None
        self._last = 0.0

    def show(self, frame: np.ndarray) -> None:
        """Display one frame, pacing to real time."""
        plt = self._plt
        if self._fig is None:
            plt.ion()
            self._fig, ax = plt.subplots(figsize=(5, 5))
            ax.set_axis_off()
            self._im = ax.imshow(frame)
            self._fig.tight_layout()
        else:
            self._im.set_data(frame)
        self._fig.canvas.draw_idle()
        self._fig.canvas.flush_events()
        wait = 1.0 / self.fps - (time.perf_counter() - self._last)
        if wait > 0:
            time.sleep(wait)
        self._last = time.perf_counter()

    def close(self) -> None:
        """Close the window."""
        if self._fig is not None:
            self._plt.close(self._fig)
            self._fig = self._im = None
