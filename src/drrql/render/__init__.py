"""Pictures and animations of the hose task: the grid, the source, the hose, the robots, the goal.

Everything here draws on a :class:`matplotlib.figure.Figure` with an explicit Agg canvas (no
pyplot, no global backend change); matplotlib is imported inside the functions so that
``import drrql`` stays fast and the core works without it.

What is drawn (cell centres are the integer points; y grows upwards):

* the grid cells (light lines) and its bounds (a dark frame);
* the source, a dark box ``S`` over the hose's fixed end (labelled in the cell's corner when a
  robot stands on it);
* the goal cell, a green square labelled ``G`` in its upper-left corner (framed when reached);
* the hose, a thick blue polyline source → R1 → … → RN under the robots;
* the robots, numbered discs R1 … RN; the tip robot RN is gold, the others light blue; robots
  sharing a cell are drawn smaller, side by side;
* with ``previous`` positions, each moved robot's old cell as a dashed ghost and an arrow to it.

Violations (names from :data:`drrql.VIOLATION_NAMES`) are highlighted in red; which robot or
segment is at fault is found by running the compiled rules (:mod:`drrql.rules`) on
sub-configurations, never by a second copy of the rules:

* ``out_of_bounds`` — the robots off the grid are red;
* ``collision`` — the robots sharing a cell (or swapping cells) are red;
* ``overstretch`` — the over-long segments are red and dashed, their length written beside them;
* ``hose_crossing`` — the hose segments that touch each other are red, the points where they touch
  are marked (a red cross, or a red ring when the point is a robot's cell); when a moving robot's
  path meets the old hose, the old hose is drawn dashed grey, the segment it met dashed red, the
  robot's ghost and arrow red.

Files are written atomically (:mod:`drrql.atomic`): on failure the target is left untouched.

Modules: :mod:`.faults` (what is at fault, by the kernel), :mod:`.draw` (one helper per layer),
:mod:`.files` (PNG, episodes, GIF).
"""

from .draw import draw, frame_limits
from .faults import (
    Crossings,
    as_positions,
    colliding_robots,
    hose_crossings,
    off_grid_robots,
    outcome_text,
    overstretched_segments,
    static_violations,
)
from .files import MODES, Frame, episode_frames, frame_title, random_actions, save_gif, save_png

__all__ = [
    "MODES",
    "Crossings",
    "Frame",
    "as_positions",
    "colliding_robots",
    "draw",
    "episode_frames",
    "frame_limits",
    "frame_title",
    "hose_crossings",
    "off_grid_robots",
    "outcome_text",
    "overstretched_segments",
    "random_actions",
    "save_gif",
    "save_png",
    "static_violations",
]
