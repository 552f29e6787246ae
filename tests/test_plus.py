"""drrql-plus (docs/spec.md §6): backups computed by hand, prioritized sweeping against value
iteration, vetoes at the first failure without noise and noise-proof vetoes with it, the greedy
optimum on small tasks, and an exact resume."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_drrql import TINY2, value_iteration

from drrql import HoseTask
from drrql.config import LearnerConfig, RunConfig
from drrql.constants import DOWN, LEFT, N_ACTIONS, NONE, RIGHT, UP
from drrql.errors import ConfigError, MemoryBudgetError, TrainingStoppedError
from drrql.learners.plus import PlusLearner
from drrql.learners.plus import arrays as plus_arrays
from drrql.learners.plus import kernel as plus_kernel
from drrql.learners.plus import values as plus_values
from drrql.protocol import train
from drrql.search import fewest_round_robin_moves
from drrql.vetoes import is_vetoed, module_keys, wilson_lower

#: One robot on a 5×5 grid: two cells right of its start is the goal.
LINE = HoseTask(half_width=2, start=[(0, 1)], goal=(2, 1), max_segment=3.0, max_cycles=10)


def plus(task, **fields) -> PlusLearner:
    return PlusLearner(task, LearnerConfig(learner="drrql-plus", **fields))


def observe(agent, positions, robot, action):
    """Feed robot ``robot`` executing ``action`` at ``positions`` to every robot's model, as the
    kernel does after a real move; returns the move."""
    task, a, lay = agent.task, agent.arrays(), agent.task.layout
    verts = task.vertices(positions)
    code = task.encode(positions)
    scratch = np.empty_like(verts)
    move = task.local_move(positions, robot, action)
    for i in range(task.n_robots):
        row = plus_kernel.node_row(
            a, i, verts, code, robot, agent.params, lay, task.disc_index, scratch, True
        )
        plus_kernel.see_safe(a, i, row, verts, agent.params, lay, task.disc_index)
        nxt = plus_kernel.TERMINAL
        if not move.terminal:
            new = task.vertices(move.positions)
            turn = (robot + 1) % task.n_robots
            nxt = plus_kernel.node_row(
                a, i, new, task.encode(move.positions), turn, agent.params, lay, task.disc_index,
                scratch, True,
            )  # fmt: skip
            plus_kernel.see_safe(a, i, nxt, new, agent.params, lay, task.disc_index)
        plus_kernel.observe_move(a, i, row, action, nxt, move.reward, agent.params, lay)
    return move


def q_of(agent, robot, positions, turn):
    row = agent.table.row(robot, agent.task.encode(positions) * agent.task.n_robots + turn)
    return agent.table["q"][robot, row].copy()


def test_backups_by_hand():
    """right, right reaches the goal: Q(s1, right) = 10; Q(s0, right) = γ_p · max_b Q(s1, b) = 9.9;
    an action seen to fail is worth the failure reward; an unseen one stays 0."""
    agent = plus(LINE)
    s0, s1 = [(0, 1)], [(1, 1)]
    observe(agent, s1, 0, RIGHT)  # the goal
    observe(agent, s0, 0, RIGHT)
    assert q_of(agent, 0, s1, 0)[RIGHT] == 10.0
    assert q_of(agent, 0, s0, 0)[RIGHT] == pytest.approx(0.99 * 10.0, abs=1e-12)
    observe(agent, s0, 0, UP)  # (0, 2): fine, worth 0 — its node knows nothing yet
    assert q_of(agent, 0, s0, 0)[UP] == 0.0
    observe(agent, [(0, 2)], 0, UP)  # off the grid: the UTS reward
    assert q_of(agent, 0, [(0, 2)], 0)[UP] == -1.0
    assert q_of(agent, 0, s0, 0)[UP] == pytest.approx(0.99 * 0.0)  # max over the safe set: 0
    assert q_of(agent, 0, s0, 0)[DOWN] == 0.0  # never seen


def test_two_robots_value_across_a_teammates_turn():
    """Robot 1's value of a state before robot 2's turn is robot 2's best known action there."""
    task = HoseTask(half_width=3, start=[(1, 0), (2, 0)], goal=(3, 0), max_segment=2.0)
    agent = plus(task)
    s = [(1, 0), (2, 0)]
    observe(agent, s, 1, RIGHT)  # robot 2 reaches the goal
    observe(agent, s, 1, UP)  # and could also go up, worth nothing known
    observe(agent, s, 0, NONE)  # robot 1 waits: the state after is robot 2's node s
    for robot in range(2):  # both robots' models agree
        assert q_of(agent, robot, s, 1)[RIGHT] == 10.0
        assert q_of(agent, robot, s, 0)[NONE] == pytest.approx(0.99 * 10.0)


def test_prioritized_sweeping_reaches_value_iteration():
    """Trained on a small task, then swept until the queue is empty: every value known to a robot
    equals value iteration over that robot's learned model, and the start's value is V*."""
    task = {"half_width": 2, "start": [(1, 0), (1, 1)], "goal": (-1, 1), "max_segment": 1.5}
    config = RunConfig.from_overrides({"learner": "drrql-plus", "episodes": 400, **task})
    agent = PlusLearner(config.task, config.learner)
    agent.train(0, 400, np.random.default_rng(3))
    a, p, lay = agent.arrays(), agent.params, config.task.layout
    for i in range(config.task.n_robots):
        while a.heap_size[i]:
            plus_values.plan(a, i, p._replace(budget=10_000), np.random.default_rng(0), lay)
        rows = int(a.size[i])
        nxt, rew, safe = a.nxt[i, :rows], a.rew[i, :rows], a.safe[i, :rows]
        q = np.zeros((rows, 5))
        for _ in range(3000):  # value iteration over the learned model, untried entries 0
            v = np.array([max(q[r, b] for b in range(5) if safe[r] >> b & 1) for r in range(rows)])
            q = np.where(
                nxt >= 0,
                rew + p.plan_gamma * v[np.maximum(nxt, 0)],
                np.where(nxt == plus_kernel.TERMINAL, rew, 0.0),
            )
        known = nxt != plus_kernel.UNKNOWN
        np.testing.assert_allclose(a.q[i, :rows][known], q[known], atol=1e-6)
    q_star = value_iteration(config.task, p.plan_gamma, sweeps=600)
    start = config.task.encode(config.task.start_positions)
    v_star = max(q_star[(start, 0, b)] for b in range(5))
    assert q_of(agent, 0, config.task.start_positions, 0).max() == pytest.approx(v_star, abs=1e-6)


@pytest.mark.parametrize("task", [TINY2, HoseTask(half_width=3, start=[(1, 1), (2, 2), (1, 3)], goal=(-2, 0), max_segment=2.0, max_cycles=40)], ids=["n2", "n3"])  # fmt: skip
def test_greedy_optimum_on_small_tasks(task):
    config = RunConfig.from_overrides({"learner": "drrql-plus", "episodes": 1000, "eval_every": 100, "eval_start": 100,
                                       **{f: getattr(task, f) for f in ("half_width", "start", "goal", "max_segment", "max_cycles")}})  # fmt: skip
    result = train(config, 0, progress=False)
    best = min(
        e.length for e in result.evaluations if e.policy == "round_robin" and e.outcome == "goal"
    )
    assert best == fewest_round_robin_moves(config.task).length


def test_vetoes_at_the_first_failure_without_noise():
    """Deterministic task: every pair that ever failed is vetoed and was never tried again."""
    agent = plus(HoseTask(), episodes=300)
    agent.train(0, 300, np.random.default_rng(0))
    fails, tries = agent.vetoes.fails, agent.vetoes.tries
    assert not agent.veto_noisy.any()
    assert fails.sum() > 50  # it did fail, often
    # a module's key decides its classes, so a failing pair fails on every try: one try each
    assert fails.max() == 1 and np.all(tries[fails > 0] == 1)


def _pairs(agent):
    """Every (robot, module, key, action) pair a robot's own states touch, with a state where
    the robot stands in that pair's key (its own nodes only)."""
    task, lay = agent.task, agent.task.layout
    out = {}
    for robot in range(task.n_robots):
        for row, key in enumerate(agent.table.visited_keys(robot)):
            code, turn = divmod(int(key), task.n_robots)
            if turn != robot:
                continue
            pos = task.decode(code)
            flags = int(agent.table["flags"][robot, row])
            keys = module_keys(
                task.vertices(pos), robot, flags, lay, task.disc_index, agent.vetoes.base
            )
            for m, k in enumerate(keys):
                for c in range(4):
                    out.setdefault((robot, m, int(k), c), pos)
    return out


def _fails_when_executed(task, positions, robot, module, action) -> bool:
    """Whether executing ``action`` violates a class that feeds ``module`` (the module's key
    decides it, so one representative state is enough)."""
    from drrql.vetoes import MODULE_FEEDS

    return bool(task.local_move(positions, robot, action).bits & MODULE_FEEDS[module])


NOISY = HoseTask(half_width=2, start=[(1, 0), (1, 1)], goal=(-1, 1), max_segment=1.5, slip=0.3)


def test_noise_proof_vetoes_blamed_on_the_executed_action():
    """Slip 0.3: blamed on the action the robot saw itself execute, no pair whose true failure
    probability is 0 ever fails (so none is vetoed), and a pair that always fails fails on
    every execution (its commands stop at the first; slips may still execute it)."""
    agent = plus(NOISY, episodes=2000)
    agent.train(0, 2000, np.random.default_rng(11))
    assert agent.veto_noisy.all()
    fails, tries, vetoed = agent.vetoes.fails, agent.vetoes.tries, 0
    for (robot, m, k, c), pos in _pairs(agent).items():
        f = fails[robot, k, c]
        if _fails_when_executed(NOISY, pos, robot, m, c):
            assert f == tries[robot, k, c]
            vetoed += f > 0
        else:
            assert f == 0, (robot, m, k, c)
    assert vetoed > 10


def test_noise_proof_vetoes_blamed_on_the_command():
    """Slip 0.3, failures blamed on the command (as D-RR-QL blames them): a safe action that
    failed once through a slip is not vetoed by the confidence rule, while the paper's
    first-failure rule vetoes it for good."""
    found = {}
    for rule in (True, False):
        agent = plus(NOISY, episodes=2000, veto_executed=False, noise_proof_vetoes=rule)
        agent.train(0, 2000, np.random.default_rng(11))
        fails, tries = agent.vetoes.fails, agent.vetoes.tries
        slipped = [
            (robot, k, c)
            for (robot, m, k, c), pos in _pairs(agent).items()
            if fails[robot, k, c] == 1 and not _fails_when_executed(NOISY, pos, robot, m, c)
        ]
        allowed = [
            is_vetoed(
                fails[r, k, c], tries[r, k, c], agent.params.veto_threshold, agent.params.veto_z,
                True,
            )
            for r, k, c in slipped
        ]  # fmt: skip
        found[rule] = (len(slipped), sum(allowed))
    assert found[True][0] > 0 and found[True][1] == 0  # none of them vetoed
    assert found[False][0] > 0 and found[False][1] == found[False][0]  # all of them vetoed


@pytest.mark.parametrize("slip", [0.0, 0.1])
def test_a_stopped_and_resumed_run_is_identical(tmp_path, slip):
    config = RunConfig.from_overrides(
        {"learner": "drrql-plus", "episodes": 300, "slip": slip, "max_cycles": 100}
    )
    straight = train(config, 4, progress=False)
    path = tmp_path / "ck.npz"
    calls = [0]

    def stop_soon() -> bool:
        calls[0] += 1
        return calls[0] > 2

    with pytest.raises(TrainingStoppedError):
        train(
            config, 4, progress=False, checkpoint=path, checkpoint_every=100, should_stop=stop_soon
        )
    resumed = train(config, 4, progress=False, checkpoint=path, checkpoint_every=100)
    assert [vars(e) for e in resumed.evaluations] == [vars(e) for e in straight.evaluations]
    for name, value in straight.learner.state_arrays().items():
        np.testing.assert_array_equal(resumed.learner.state_arrays()[name], value, err_msg=name)


def test_fields_are_validated():
    for field, value in (
        ("plan", "astar"),
        ("plan_budget", -1),
        ("plan_gamma", 1.5),
        ("caution", 2.0),
        ("imagine_depth", 0),
        ("imagine_depth", 5),
        ("joint_trials", -1),
        ("joint_trials", 10_001),
        ("joint_gamma", 0.0),
        ("joint_gamma", 1.5),
    ):
        with pytest.raises(ConfigError, match=field):
            LearnerConfig(learner="drrql-plus", **{field: value})


def test_wilson_bound():
    assert wilson_lower(0, 10, 1.64) == 0.0
    assert wilson_lower(3, 3, 1.64) > 0.5 > wilson_lower(2, 2, 1.64)
    assert wilson_lower(1, 20, 1.64) < 0.05
    assert LEFT == 3 and DOWN == 2  # the action names used above


def _known_entries_agree_with_the_rules(agent, task) -> int:
    """Check each known entry of every robot's model against the rules; return their number."""
    a = agent.arrays()
    count = 0
    for i in range(task.n_robots):
        for row in range(int(a.size[i])):
            pos, turn = task.decode(int(a.code[i, row])), int(a.turn[i, row])
            for b in range(5):
                nxt = int(a.nxt[i, row, b])
                if nxt == plus_kernel.UNKNOWN:
                    continue
                count += 1
                move = task.local_move(pos, turn, b)
                assert a.rew[i, row, b] == move.reward
                if nxt == plus_kernel.TERMINAL:
                    assert move.terminal
                else:
                    assert not move.terminal
                    assert int(a.code[i, nxt]) == task.encode(move.positions)
                    assert int(a.turn[i, nxt]) == (turn + 1) % task.n_robots
    return count


def test_every_model_entry_agrees_with_the_rules():
    """Observed and inferred entries alike (``infer_safe``): each known entry of every robot's
    model is what the rules give for executing the action at the node's state; inference fills
    entries that were never executed, and only the ones the rules make safe."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2), (1, 3)], goal=(-2, 0), max_segment=2.0, max_cycles=40)  # fmt: skip
    _known_entries_agree_with_the_rules(_trained(task, infer_safe=True), task)
    # trained without inference, every known entry was executed; inferring afterwards adds more
    agent = _trained(task, infer_safe=False)
    executed = _known_entries_agree_with_the_rules(agent, task)
    a, params, lay = agent.arrays(), agent.params._replace(infer_safe=True), task.layout
    for i in range(task.n_robots):
        for row in range(int(a.size[i])):
            plus_kernel.infer_row(a, i, row, params, lay, task.disc_index)
    assert _known_entries_agree_with_the_rules(agent, task) > executed


def _trained(task, **fields) -> PlusLearner:
    agent = plus(task, **fields)
    agent.train(0, 300, np.random.default_rng(5))
    return agent


def _robot1_values_up(agent):
    """Robot 1 has moved up at the start (to a node of its own) and backed up a route to the
    goal through it: Q(start, up) = γ_p · R_goal."""
    task, a, lay = agent.task, agent.arrays(), agent.task.layout
    verts = task.vertices(task.start)
    scratch = np.empty_like(verts)
    row = plus_kernel.node_row(a, 0, verts, task.encode(task.start), 0, agent.params, lay, task.disc_index, scratch, True)  # fmt: skip
    plus_kernel.see_safe(a, 0, row, verts, agent.params, lay, task.disc_index)
    up = task.local_move(task.start, 0, UP).positions
    a.nxt[0, row, UP] = plus_kernel.node_row(a, 0, task.vertices(up), task.encode(up), 1, agent.params, lay, task.disc_index, scratch, True)  # fmt: skip
    a.q[0, row, UP] = 0.99 * 10.0


def _composed_at_start(task, setup, **fields):
    """The composed joint action at the start of ``task`` for a learner whose every pair was
    seen (every move proven safe) except a flagged direction, which always failed, whose robot 1
    values moving up (:func:`_robot1_values_up`) and whose tip saw the goal reward on cell
    (1, 0); ``setup(arrays)`` changes more before composing."""
    from drrql.learners.plus.greedy import composed_actions_plus
    from drrql.learners.round_robin.compose import message_buffers
    from drrql.vetoes import COLLISION_MODULE

    agent = plus(task, **fields)
    a = agent.arrays()
    a.veto_tries[:] = 1
    base = a.veto_base[COLLISION_MODULE]
    for flags in range(16):
        for d in range(4):
            if flags >> d & 1:
                a.veto_fails[:, base + flags, d] = 1
    a.goal_cell[1] = (1 + task.half_width) * (2 * task.half_height + 1) + task.half_height
    _robot1_values_up(agent)
    setup(a)
    actions = np.empty(task.n_robots, dtype=np.int64)
    composed_actions_plus(
        task.layout, task.disc, task.disc_index, agent.params, task.encode(task.start), a,
        actions, message_buffers(task), agent.joint_plan(),
    )  # fmt: skip
    return actions.tolist()


#: Robot 1 on (1, 0), the tip on (2, 0): the tip's best move is onto robot 1's cell.
VACATE = HoseTask(half_width=3, start=[(1, 0), (2, 0)], goal=(-2, 0), max_segment=2.0)


def test_composed_robot_waits_for_a_cell_being_vacated():
    """Robot 1 leaves (1, 0) up while the tip wants that cell (the goal it saw): Eq. 15 predicts
    the cell free, but the joint move is simultaneous and is then a hose crossing. With
    ``simultaneous_safe`` the tip, whose collision module vetoes moving onto a robot (its flag
    at the start state), waits instead."""
    chosen = {
        on: _composed_at_start(VACATE, lambda a: None, simultaneous_safe=on) for on in (True, False)
    }
    assert chosen[False] == [UP, LEFT]
    assert VACATE.move(VACATE.start, chosen[False]).outcome == "hose_crossing"
    assert chosen[True] == [UP, NONE]


def test_composed_robot_without_a_known_route_waits():
    """Ties go to the lowest action only among moves with a route to the goal: when robot 1's up
    is worth no more than none (0, nothing backed up), it waits, and so does the tip, whose
    goal cell is then out of its reach (a stateless joint policy moving blindly on ties was
    measured to cycle until the cap)."""

    def no_route(a):
        a.q[0] = 0.0

    assert _composed_at_start(VACATE, no_route, simultaneous_safe=False) == [NONE, NONE]


def test_composed_under_noise_keeps_a_move_one_unlikely_slip_would_break():
    """Robot 1 slips 10 % of the time (p̂ = 1.25 · 8/100): in the predicted state where it
    stayed (probability 0.02), the tip's move onto (1, 0) is vetoed (a robot is there), in the
    likeliest one (robot 1 moved up, 0.92) it reaches the goal. The tip takes it: an action need
    only be safe in the likeliest predicted state (docs/spec.md §6.4), not in every one. (Eq. 15's
    choice: robot 1 would otherwise plan the joint step, as it has seen its action slip.)"""

    def slipping(a):
        a.slips[0] = (100, 8)

    chosen = _composed_at_start(VACATE, slipping, simultaneous_safe=False, joint_trials=0)
    assert chosen == [UP, LEFT]


def test_imagined_rows_come_after_goal_and_slip_and_agree_with_the_rules():
    """``imagine``: once a robot has seen the goal and its own action slip, the proven moves of
    the nodes it saw create rows for the nodes they lead to (never reached by a real move), and
    those rows' entries are the rules' too; without noise no row is imagined. (With the flags
    of every node known, ``sensed_flags = false``: an imagined row's flags are not sensed, so
    by default it proves no move and imagining goes no deeper than one move.)"""

    def small(slip: float) -> HoseTask:
        return HoseTask(half_width=3, start=[(1, 1), (2, 2), (1, 3)], goal=(-2, 0), max_segment=2.0, max_cycles=40, slip=slip)  # fmt: skip

    def imagined_rows(agent) -> int:
        a = agent.arrays()
        return sum(int((a.real[i, : a.size[i]] == 0).sum()) for i in range(len(a.size)))

    def trained(task, **fields):
        return _trained(task, sensed_flags=False, **fields)

    agent = trained(small(0.1))  # imagine_depth 3, the default
    assert (agent.goal_cell >= 0).all() and agent.veto_noisy.all()
    _known_entries_agree_with_the_rules(agent, small(0.1))  # every depth's rows included
    counts = [imagined_rows(trained(small(0.1), imagine_depth=d)) for d in (1, 2)]
    counts += [imagined_rows(agent)]
    deepest = trained(small(0.1), imagine_depth=4)
    _known_entries_agree_with_the_rules(deepest, small(0.1))
    counts += [imagined_rows(deepest)]
    assert 0 < counts[0] < counts[1] < counts[2] < counts[3]  # each depth reaches further
    assert imagined_rows(trained(small(0.1), imagine=False)) == 0
    quiet = trained(small(0.0))
    assert (quiet.goal_cell >= 0).all() and imagined_rows(quiet) == 0


def test_room_for_imagined_rows_is_kept_only_under_noise():
    """Each training episode reserves room for its rows: one per local move (400 cycles of 4
    robots, plus 2), and under noise 5 + 25 + 125 more per move for the rows imagined three
    proven moves deep. Without noise no robot sees its action slip, so none imagines."""
    moves = 400 * 4 + 2
    assert plus_arrays.row_headroom(400, 4, 0.0, True, 3) == moves
    assert plus_arrays.row_headroom(400, 4, 0.1, True, 3) == moves * 156
    assert plus_arrays.row_headroom(400, 4, 0.1, True, 1) == moves * 6
    assert plus_arrays.row_headroom(400, 4, 0.1, False, 3) == moves


def test_fear_slips_values_an_unproven_slip_as_a_violation():
    """The slip term of V^x after the goal, by hand, at s0 of LINE with p̂ = 0.5. Known: right
    (Q = 0.99 · 10 = 9.9) and none (inferred: it moves nothing, back to s0, Q = 0.99 · 9.9 =
    9.801), the same for Q^e and Q^x. Never seen: up, down, left, each with the bound 10 · 0.99
    (the goal one cell beyond any tip move), none of them proven safe. Without ``fear_slips`` an
    unseen executed action counts as the best choice: V^x = 0.5 · 9.9 + 0.1 · (9.9 + 9.801 +
    3 · 9.9) = 9.8901. With it each counts −1: V^x = 0.5 · 9.9 + 0.1 · (9.9 + 9.801 − 3) =
    6.6201, which V^e is either way (an unproven unseen move is worth the violation to it)."""
    s0, s1 = [(0, 1)], [(1, 1)]
    for fear, expected_vx in ((False, 9.8901), (True, 6.6201)):
        agent = plus(LINE, fear_slips=fear)
        lay = LINE.layout
        agent.goal_cell[0] = (2 + lay.half_width) * (2 * lay.half_height + 1) + 1 + lay.half_height
        observe(agent, s1, 0, RIGHT)
        observe(agent, s0, 0, RIGHT)
        row = agent.table.row(0, LINE.encode(s0))
        ve, vx = plus_values.node_values(agent.arrays(), 0, row, agent.params, 0.5, lay)
        assert vx == pytest.approx(expected_vx, abs=1e-12)
        assert ve == pytest.approx(6.6201, abs=1e-12)


def test_tables_past_the_memory_budget_stop_by_name():
    """A growth of the tables that would pass ``memory_budget_gb`` is refused before it is
    made, naming the field; within the budget the same run trains to the end."""
    config = RunConfig.from_overrides(
        {"learner": "drrql-plus", "episodes": 200, "max_cycles": 100, "memory_budget_gb": 0.01}
    )
    agent = PlusLearner(config.task, config.learner)
    with pytest.raises(MemoryBudgetError, match="memory_budget_gb") as info:
        agent.train(0, 200, np.random.default_rng(0))
    assert "over the budget of 0.01 GiB" in str(info.value)
    assert agent.nbytes() <= 0.01 * 2**30
    roomy = PlusLearner(config.task, dataclasses.replace(config.learner, memory_budget_gb=1.0))
    roomy.train(0, 200, np.random.default_rng(0))


@pytest.mark.parametrize("veto_executed", [True, False])
def test_under_slip_every_proven_move_breaks_nothing(veto_executed: bool) -> None:
    """Under slip a proof rests on counts charged to the executed action (a command that slipped
    to a harmless action says nothing of the command): with failures blamed on the command too,
    the robot's second copy of its own counts does. Every move proven safe at any row breaks
    nothing, and every model entry is what the rules give."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.3)  # fmt: skip
    agent = _trained(task, veto_executed=veto_executed)
    a = agent.arrays()
    checked = 0
    for i in range(task.n_robots):
        for row in range(int(a.size[i])):
            pos, turn = task.decode(int(a.code[i, row])), int(a.turn[i, row])
            for b in range(N_ACTIONS - 1):
                if a.proven[i, row] >> b & 1:
                    assert not task.local_move(pos, turn, b).violations, (i, row, b)
                    checked += 1
    assert checked > 50
    _known_entries_agree_with_the_rules(agent, task)


def test_a_tip_leaving_the_grid_does_not_reach_the_goal():
    """Cell indices run column by column, so the cell past a column's top edge has the index of
    the next column's bottom cell; a goal there is not reached by leaving the grid."""
    task = HoseTask(half_width=3, half_height=2, start=[(1, 1), (2, 2)], goal=(-1, 1), max_segment=2.0)  # fmt: skip
    agent = plus(task)
    a, lay = agent.arrays(), task.layout
    tip_robot = task.n_robots - 1
    top = plus_values.cell_index(0, lay.half_height, lay)
    aliased = plus_values.cell_index(1, -lay.half_height, lay)
    assert aliased == top + 1  # the index one past the top edge
    a.goal_cell[tip_robot] = aliased
    assert not plus_values.tip_reaches_goal(a, tip_robot, top, tip_robot, UP, lay)
    a.goal_cell[tip_robot] = top  # one move up from the cell below it
    below = plus_values.cell_index(0, lay.half_height - 1, lay)
    assert plus_values.tip_reaches_goal(a, tip_robot, below, tip_robot, UP, lay)
    assert not plus_values.tip_reaches_goal(a, tip_robot - 1, below, tip_robot, UP, lay)


@pytest.mark.parametrize("sensed_flags", [True, False])
def test_a_robot_knows_the_obstacle_flags_it_sensed_only(sensed_flags: bool) -> None:
    """The flags are a sensor's: robot i knows its own, in a real state it was in. A teammate's
    node and an imagined one keep them unknown (and prove no move but ``none``); the rules'
    flag function is read at every node only with ``sensed_flags = false``."""
    task = HoseTask(half_width=3, start=[(1, 1), (2, 2)], goal=(-1, 2), max_segment=2.0, max_cycles=40, slip=0.3)  # fmt: skip
    agent = _trained(task, sensed_flags=sensed_flags)
    a = agent.arrays()
    kinds = {"own real": 0, "unknown": 0, "imagined": 0}
    for i in range(task.n_robots):
        for row in range(int(a.size[i])):
            pos, turn = task.decode(int(a.code[i, row])), int(a.turn[i, row])
            flags = int(a.flags[i, row])
            sensed = turn == i and bool(a.real[i, row])
            kinds["imagined"] += not a.real[i, row]
            if sensed or not sensed_flags:
                truth = task.obstacle_flags(pos, turn)
                assert flags == sum(1 << d for d in range(4) if truth[d]), (i, row)
                kinds["own real"] += sensed
            else:
                assert flags == plus_arrays.UNSENSED, (i, row)
                assert a.proven[i, row] == 1 << NONE, (i, row)
                kinds["unknown"] += 1
    assert kinds["own real"] > 20 and kinds["imagined"] > 20
    assert (kinds["unknown"] > 20) == sensed_flags
