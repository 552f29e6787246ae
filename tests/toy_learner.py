"""A toy learner that lives outside the package, to show that a new learner is one file plus
one registry row: it moves uniformly at random while training and its greedy policy is the
lowest action whose single move stays legal (found by trying each move on the task's rules)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from drrql.constants import GOAL, N_ACTIONS, NONE, OK, OUTCOME_NAMES
from drrql.learners.base import FIRST_TRAIN_GOAL, LOCAL_MOVES, TIP_CELLS, TrainingRecord


class ToyRandomLearner(TrainingRecord):
    POLICIES = ("round_robin",)

    def __init__(self, task: Any, cfg: Any) -> None:
        self.task, self.cfg = task, cfg
        self._new_record(task)

    def _mark(self, positions: np.ndarray) -> None:
        x, y = positions[-1]
        cell = (x + self.task.half_width, y + self.task.half_height)
        if not self.tip_seen[cell]:
            self.tip_seen[cell] = True
            self.counters[TIP_CELLS] += 1

    def train(self, first_episode: int, last_episode: int, rng: np.random.Generator) -> None:
        task = self.task
        for episode in range(first_episode, last_episode):
            pos = task.start_positions
            self._mark(pos)
            for t in range(task.max_cycles * task.n_robots):
                move = task.local_move(pos, t % task.n_robots, int(rng.integers(N_ACTIONS)))
                self.counters[LOCAL_MOVES] += 1
                if move.outcome == "goal" and self.counters[FIRST_TRAIN_GOAL] < 0:
                    self.counters[FIRST_TRAIN_GOAL] = episode
                if move.terminal:
                    break
                pos = move.positions
                self._mark(pos)

    def evaluate(
        self, policy: str, max_cycles: int, rng: np.random.Generator
    ) -> tuple[float, int, int]:
        task, gamma = self.task, self.cfg.gamma
        pos, ret, outcome = task.start_positions, 0.0, OK
        for t in range(max_cycles * task.n_robots):
            robot = t % task.n_robots
            legal = [a for a in range(N_ACTIONS) if not task.local_move(pos, robot, a).terminal]
            move = task.local_move(pos, robot, legal[0] if legal else NONE)
            ret += gamma**t * move.reward
            outcome = OUTCOME_NAMES.index(move.outcome)
            if move.terminal:
                return ret, outcome, t + 1
            pos = move.positions
        return ret, outcome if outcome != GOAL else OK, max_cycles * task.n_robots

    def visited_states(self) -> int:
        return self.tip_cells

    def nbytes(self) -> int:
        return self.tip_seen.nbytes + self.counters.nbytes

    def state_arrays(self) -> dict[str, np.ndarray]:
        return {"tip_seen": self.tip_seen, "counters": self.counters}

    def load_state_arrays(self, arrays: Mapping[str, Any]) -> None:
        self.tip_seen[:] = arrays["tip_seen"]
        self.counters[:] = arrays["counters"]
