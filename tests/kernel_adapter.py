"""The compiled rules behind the reference's call signature, so one test can check both."""

from __future__ import annotations

from functools import lru_cache

from drrql import HoseTask
from drrql.constants import NONE


@lru_cache(maxsize=256)
def task_for(n, half_width, half_height, source, goal, max_segment, check_crossing):
    """A HoseTask with these rules; its start (a straight line from the source) only has to be valid."""
    for direction in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        start = tuple(
            (source[0] + direction[0] * (k + 1), source[1] + direction[1] * (k + 1))
            for k in range(n)
        )
        try:
            return HoseTask(
                half_width=half_width,
                half_height=half_height,
                source=source,
                goal=goal,
                start=start,
                max_segment=max_segment,
                check_crossing=check_crossing,
            )
        except ValueError:
            continue
    raise ValueError("no straight-line start fits this grid")


def _task(n, *, half_width, half_height, source, goal, max_segment, check_crossing=True):
    return task_for(
        n, half_width, half_height, tuple(source), tuple(goal), max_segment, check_crossing
    )


def kernel_move(positions, actions, **task):
    result = _task(len(positions), **task).move(positions, actions)
    return [tuple(map(int, p)) for p in result.positions], result.outcome, result.violations


def kernel_local_move(positions, robot, action, **task):
    actions = [NONE] * len(positions)
    actions[robot] = action
    return kernel_move(positions, actions, **task)


def kernel_flags(positions, robot, **task):
    return _task(len(positions), **task).obstacle_flags(positions, robot)


def kernel_state_valid(positions, **task):
    return kernel_move(positions, [NONE] * len(positions), **task)[2]
