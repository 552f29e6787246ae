"""Rendering for the PettingZoo environments: frames as RGB arrays and a window for "human".

matplotlib is imported here only inside the functions (``import drrql`` must not import it).
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

import numpy as np

#: The render modes of both environments (``None`` means no rendering).
RENDER_MODES = ("human", "rgb_array")
#: Frames per second of the "human" window (one local move or joint step per frame).
RENDER_FPS = 4

_NON_INTERACTIVE = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}
_warned_no_display = False


def figure_rgb(figure: Any) -> np.ndarray:
    """A matplotlib Figure rendered on an Agg canvas, as an (H, W, 3) uint8 array."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(figure)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def display_available() -> bool:
    """Whether a "human" window can be shown: a display (on Linux, $DISPLAY or
    $WAYLAND_DISPLAY) and an interactive matplotlib backend. pyplot is imported only when the
    display test passes."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return False
    if os.environ.get("MPLBACKEND", "").lower() in _NON_INTERACTIVE:
        return False
    import matplotlib.pyplot as plt

    return plt.get_backend().lower() not in _NON_INTERACTIVE


def warn_no_display() -> None:
    """Say once per process that "human" rendering shows nothing here."""
    global _warned_no_display
    if not _warned_no_display:
        _warned_no_display = True
        warnings.warn(
            'render_mode="human": no display or no interactive matplotlib backend; nothing is '
            'shown (render_mode="rgb_array" returns the frames instead)',
            UserWarning,
            stacklevel=3,
        )


class Viewer:
    """A pyplot window showing one frame at a time (opened by the first frame)."""

    def __init__(self, frame: np.ndarray, title: str) -> None:
        import matplotlib.pyplot as plt

        self._plt = plt
        h, w = frame.shape[:2]
        self.figure = plt.figure(figsize=(w / 100, h / 100), dpi=100)
        self._ax = self.figure.add_axes((0.0, 0.0, 1.0, 1.0))
        self._ax.set_axis_off()
        self._image = self._ax.imshow(frame)
        self._shape = frame.shape
        manager = self.figure.canvas.manager
        if manager is not None:
            manager.set_window_title(title)
        plt.show(block=False)

    @property
    def is_open(self) -> bool:
        """False once the window was closed (by the user or :meth:`close`)."""
        return bool(self._plt.fignum_exists(self.figure.number))

    def show(self, frame: np.ndarray, fps: float) -> None:
        """Replace the picture by ``frame`` and let the window draw it for 1 / fps seconds."""
        if frame.shape != self._shape:  # the view widened (a robot off the grid)
            self._ax.clear()
            self._ax.set_axis_off()
            self._image = self._ax.imshow(frame)
            self._shape = frame.shape
        else:
            self._image.set_data(frame)
        self.figure.canvas.draw_idle()
        self._plt.pause(1.0 / fps)

    def close(self) -> None:
        """Close the window."""
        self._plt.close(self.figure)


class HumanRendering:
    """The "human" mode of one environment: a :class:`Viewer` when a display is available,
    otherwise nothing (after one warning per process)."""

    def __init__(self, title: str) -> None:
        self._title = title
        self._viewer: Viewer | None = None
        self._disabled = False

    def show(self, make_frame: Any, fps: float) -> None:
        """Show ``make_frame()`` (called only when there is a window to show it in)."""
        if self._disabled:
            return
        if self._viewer is None:
            if not display_available():
                self._disabled = True
                warn_no_display()
                return
            frame = make_frame()
            self._viewer = Viewer(frame, self._title)
            self._viewer.show(frame, fps)
            return
        if not self._viewer.is_open:  # closed by the user: stop drawing
            self._disabled = True
            return
        self._viewer.show(make_frame(), fps)

    def close(self) -> None:
        """Close the window, if one is open."""
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
