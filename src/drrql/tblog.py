"""An optional TensorBoard writer for the evaluations of a run (``--tensorboard DIR``).

:class:`TensorBoardLog` is a callable for :func:`drrql.protocol.train`'s ``on_evaluation``: at
every evaluation point it writes, at step = training episodes done,

* ``<policy>/return`` — the greedy discounted return (the mean over the point's evaluation
  episodes when there are several, slip > 0);
* ``<policy>/goal_rate`` — the share of those episodes that reached the goal;
* ``<policy>/length`` — their mean length (local moves for round_robin, joint steps otherwise);
* ``tip_cells`` — distinct tip cells met in training so far.

It uses ``tensorboardX`` (``pip install 'drrql[tensorboard]'``), else ``torch``'s
``torch.utils.tensorboard`` when torch is installed; with neither, making one raises
:class:`ImportError` saying what to install. A resumed run re-logs its points from the checkpoint
on, with ``purge_step`` set there, so TensorBoard drops what the interrupted try logged past it.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

INSTALL_HINT = (
    "--tensorboard needs tensorboardX (pip install 'drrql[tensorboard]' or pip install "
    "tensorboardX) or torch"
)


def summary_writer_class() -> Any:
    """tensorboardX's SummaryWriter, else torch's; ImportError naming what to install."""
    try:
        from tensorboardX import SummaryWriter
    except ImportError:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise ImportError(INSTALL_HINT) from None
    return SummaryWriter


class TensorBoardLog:
    """Writes a run's evaluation points to a TensorBoard log folder (see the module docstring)."""

    def __init__(self, logdir: str | Path) -> None:
        self.logdir = Path(logdir)
        self._writer_class = summary_writer_class()  # fail before any training
        self._writer: Any = None
        self._logged: set[int] = set()

    def __call__(self, result: Any) -> None:
        """Log the evaluation points of ``result`` not logged yet."""
        points: dict[int, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
        for e in result.evaluations:
            if e.episode not in self._logged:
                points[e.episode][e.policy].append(e)
        if not points:
            return
        if self._writer is None:
            self.logdir.mkdir(parents=True, exist_ok=True)
            self._writer = self._writer_class(str(self.logdir), purge_step=min(points))
        tips = dict(result.tip_cells)
        for episode in sorted(points):
            for policy, rows in points[episode].items():
                n = len(rows)
                self._writer.add_scalar(f"{policy}/return", sum(r.ret for r in rows) / n, episode)
                goals = sum(r.outcome == "goal" for r in rows)
                self._writer.add_scalar(f"{policy}/goal_rate", goals / n, episode)
                self._writer.add_scalar(
                    f"{policy}/length", sum(r.length for r in rows) / n, episode
                )
            if episode in tips:
                self._writer.add_scalar("tip_cells", tips[episode], episode)
            self._logged.add(episode)
        self._writer.flush()

    def close(self) -> None:
        """Flush and close the log (a later call opens it again)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def chain(*callbacks: Any) -> Any:
    """One ``on_evaluation`` callable calling each of ``callbacks`` that is not None, in order."""
    active = [c for c in callbacks if c is not None]
    if not active:
        return None
    if len(active) == 1:
        return active[0]

    def call(result: Any) -> None:
        for callback in active:
            callback(result)

    return call
