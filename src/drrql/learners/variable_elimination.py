"""Exact variable elimination over factor graphs of robots' actions (5 values per variable).

#
# A *plan* fixes, once per graph and elimination order, which factors each elimination combines
# and where every factor lives in a flat workspace; the kernels only execute it. Factors 0 … F−1
# are the learner's (their values are the first ``n_init`` entries of a Q row, factor f at
# fscope[f, 1], entry Σ_m a_{scope[m]}·5^m); factor F + k is created by elimination step k.
#   fscope (F + n, 2 + n) int64: arity, workspace offset, the scope's variables (−1 padded)
#   steps  (n, 3 + maxF) int64: eliminated variable, number of factors combined, offset of its
#          best-response table in ``choice``, the combined factor ids
#   smap   (n, maxF, n) int64: for combined factor j, slot m of its scope → position of that
#          variable in the new factor's scope, −1 for the eliminated variable itself
#   final  (G,) int64: the factors left at the end (all with empty scope); their sum is the value

"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from ..constants import N_ACTIONS

#: Variable-elimination semirings: max-sum, and log-sum-exp (for exact Soft-Max sampling).
VE_MAX, VE_LOGSUMEXP = 0, 1


@njit(cache=True, inline="always")
def _step_values(k, fscope, steps, smap, ws, xd, vals):
    """vals[c] = Σ over the factors combined at step k of their value at (new scope = xd, v = c)."""
    nf = steps[k, 1]
    for c in range(N_ACTIONS):
        s = 0.0
        for j in range(nf):
            f = steps[k, 3 + j]
            idx = 0
            mul = 1
            for m in range(fscope[f, 0]):
                pos = smap[k, j, m]
                idx += (c if pos < 0 else xd[pos]) * mul
                mul *= N_ACTIONS
            s += ws[fscope[f, 1] + idx]
        vals[c] = s


@njit(cache=True, inline="always")
def _ve_forward(values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals, mode):
    """Eliminate every variable in the plan's order (``mode`` VE_MAX: max-sum, recording the best
    responses in ``choice``; VE_LOGSUMEXP: log-sum-exp of scale · values). Returns the value."""
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for e in range(n_init):
        ws[e] = values[e] * scale
    for k in range(n):
        g = n_factors + k
        arity = fscope[g, 0]
        offset = fscope[g, 1]
        size = 1
        for _ in range(arity):
            size *= N_ACTIONS
        for x in range(size):
            rest = x
            for m in range(arity):
                xd[m] = rest % N_ACTIONS
                rest //= N_ACTIONS
            _step_values(k, fscope, steps, smap, ws, xd, vals)
            best = vals[0]
            best_c = 0
            for c in range(1, N_ACTIONS):
                if vals[c] > best:
                    best = vals[c]
                    best_c = c
            if mode == VE_MAX:
                ws[offset + x] = best
                choice[steps[k, 2] + x] = best_c
            else:
                total = 0.0
                for c in range(N_ACTIONS):
                    total += np.exp(vals[c] - best)
                ws[offset + x] = best + np.log(total)
    value = 0.0
    for j in range(final.shape[0]):
        value += ws[fscope[final[j], 1]]
    return value


@njit(cache=True)
def ve_max(values, n_init, fscope, steps, smap, final, ws, choice, xd, vals):
    """max_a Σ_f values_f(a) by variable elimination (max-sum); prepares :func:`ve_argmax`."""
    return _ve_forward(
        values, 1.0, n_init, fscope, steps, smap, final, ws, choice, xd, vals, VE_MAX
    )


@njit(cache=True)
def ve_logsumexp(values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals):
    """log Σ_a exp(scale · Σ_f values_f(a)) by variable elimination; prepares :func:`ve_sample`."""
    return _ve_forward(
        values, scale, n_init, fscope, steps, smap, final, ws, choice, xd, vals, VE_LOGSUMEXP
    )


@njit(cache=True, inline="always")
def _scope_index(fscope, g, actions, xd) -> int:
    """Index of the already-fixed actions of factor g's scope (their digits into xd)."""
    x = 0
    mul = 1
    for m in range(fscope[g, 0]):
        d = actions[fscope[g, 2 + m]]
        xd[m] = d
        x += d * mul
        mul *= N_ACTIONS
    return x


@njit(cache=True)
def ve_argmax(fscope, steps, choice, xd, actions):
    """After :func:`ve_max`: a maximizer, each variable (reverse elimination order) taking its
    lowest best response to the variables fixed after it."""
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for k in range(n - 1, -1, -1):
        x = _scope_index(fscope, n_factors + k, actions, xd)
        actions[steps[k, 0]] = choice[steps[k, 2] + x]


@njit(cache=True, inline="always")
def _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, mode):
    n = steps.shape[0]
    n_factors = fscope.shape[0] - n
    for k in range(n - 1, -1, -1):
        _scope_index(fscope, n_factors + k, actions, xd)
        _step_values(k, fscope, steps, smap, ws, xd, vals)
        top = vals[0]
        for c in range(1, N_ACTIONS):
            if vals[c] > top:
                top = vals[c]
        chosen = N_ACTIONS - 1
        if mode == VE_MAX:
            n_best = 0
            for c in range(N_ACTIONS):
                if vals[c] == top:
                    n_best += 1
            pick = rng.integers(0, n_best)
            for c in range(N_ACTIONS):
                if vals[c] == top:
                    if pick == 0:
                        chosen = c
                        break
                    pick -= 1
        else:
            total = 0.0
            for c in range(N_ACTIONS):
                total += np.exp(vals[c] - top)
            u = rng.random() * total
            for c in range(N_ACTIONS):
                u -= np.exp(vals[c] - top)
                if u < 0.0:
                    chosen = c
                    break
        actions[steps[k, 0]] = chosen


@njit(cache=True)
def ve_argmax_random(fscope, steps, smap, ws, xd, vals, actions, rng):
    """After :func:`ve_max`: a maximizer, each variable's tied best responses broken uniformly."""
    _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, VE_MAX)


@njit(cache=True)
def ve_sample(fscope, steps, smap, ws, xd, vals, actions, rng):
    """After :func:`ve_logsumexp` at scale 1/τ: an exact draw from p(a) ∝ exp(Q(s, a)/τ), each
    variable (reverse elimination order) sampled from its conditional given those fixed after it."""
    _ve_backward(fscope, steps, smap, ws, xd, vals, actions, rng, VE_LOGSUMEXP)


@njit(cache=True, inline="always")
def factor_entry(fscope, f, actions) -> int:
    """Index into a Q row of factor f's entry for the joint action ``actions``."""
    idx = 0
    mul = 1
    for m in range(fscope[f, 0]):
        idx += actions[fscope[f, 2 + m]] * mul
        mul *= N_ACTIONS
    return fscope[f, 1] + idx


@njit(cache=True)
def factored_value(values, fscope, n_factors, actions) -> float:
    """Q(s, a) = Σ_f Q_f(s, a_f) for the joint action ``actions``."""
    s = 0.0
    for f in range(n_factors):
        s += values[factor_entry(fscope, f, actions)]
    return s


def min_degree_order(n_vars: int, scopes: Sequence[Sequence[int]]) -> tuple[int, ...]:
    """A greedy min-degree elimination order (ties to the lowest variable) for factor scopes."""
    nbrs: dict[int, set[int]] = {v: set() for v in range(n_vars)}
    for scope in scopes:
        for v in scope:
            nbrs[v].update(w for w in scope if w != v)
    order: list[int] = []
    remaining = set(range(n_vars))
    while remaining:
        v = min(remaining, key=lambda u: (len(nbrs[u] & remaining), u))
        live = nbrs[v] & remaining
        for w in live:
            nbrs[w].update(live - {w})
        remaining.remove(v)
        order.append(v)
    return tuple(order)


class VEPlan:
    """Exact variable elimination over factors with the given scopes, in the given order.

    ``scopes``: one tuple of distinct variables (0 … n_vars − 1) per factor, any arity ≥ 1. The
    factor values are one flat row: factor f occupies ``offsets[f]`` … + 5^|scope_f|, entry
    Σ_m a_{scope[m]}·5^m. ``order`` defaults to :func:`min_degree_order`. The value never depends
    on the order (tests check this); the cost does (5^(largest created scope + 1) per step).
    """

    def __init__(
        self,
        n_vars: int,
        scopes: Sequence[Sequence[int]],
        order: Sequence[int] | None = None,
    ) -> None:
        if n_vars < 1:
            raise ValueError(f"n_vars: {n_vars} is not allowed; must be ≥ 1")
        clean = []
        for f, scope in enumerate(scopes):
            s = tuple(int(v) for v in scope)
            if not s or len(set(s)) != len(s) or not all(0 <= v < n_vars for v in s):
                raise ValueError(
                    f"scopes[{f}]: {tuple(scope)} is not allowed; need distinct variables in "
                    f"0 … {n_vars - 1}"
                )
            clean.append(s)
        order = min_degree_order(n_vars, clean) if order is None else tuple(int(v) for v in order)
        if sorted(order) != list(range(n_vars)):
            raise ValueError(f"order: {order} is not a permutation of 0 … {n_vars - 1}")
        self.n_vars, self.scopes, self.order = n_vars, tuple(clean), order
        n_factors = len(clean)
        all_scopes: list[tuple[int, ...]] = list(clean)
        offsets, cursor = [], 0
        for s in clean:
            offsets.append(cursor)
            cursor += N_ACTIONS ** len(s)
        self.n_init = cursor
        live = list(range(n_factors))
        step_rows, maps, choice_cursor = [], [], 0
        for v in order:
            involved = [f for f in live if v in all_scopes[f]]
            new_scope = tuple(sorted({w for f in involved for w in all_scopes[f]} - {v}))
            all_scopes.append(new_scope)
            offsets.append(cursor)
            cursor += N_ACTIONS ** len(new_scope)
            step_rows.append((v, len(involved), choice_cursor, involved))
            choice_cursor += N_ACTIONS ** len(new_scope)
            maps.append(
                [[-1 if w == v else new_scope.index(w) for w in all_scopes[f]] for f in involved]
            )
            live = [f for f in live if f not in involved] + [len(all_scopes) - 1]
        max_f = max(1, max(r[1] for r in step_rows))
        self.fscope = np.full((len(all_scopes), 2 + n_vars), -1, dtype=np.int64)
        for f, s in enumerate(all_scopes):
            self.fscope[f, 0], self.fscope[f, 1] = len(s), offsets[f]
            self.fscope[f, 2 : 2 + len(s)] = s
        self.steps = np.full((n_vars, 3 + max_f), -1, dtype=np.int64)
        self.smap = np.full((n_vars, max_f, n_vars), -1, dtype=np.int64)
        for k, (v, nf, co, involved) in enumerate(step_rows):
            self.steps[k, :3] = (v, nf, co)
            self.steps[k, 3 : 3 + nf] = involved
            for j, m in enumerate(maps[k]):
                self.smap[k, j, : len(m)] = m
        self.final = np.array(live, dtype=np.int64)
        self.offsets = np.array(offsets[:n_factors], dtype=np.int64)
        self.ws = np.zeros(cursor, dtype=np.float64)
        self.choice = np.zeros(max(1, choice_cursor), dtype=np.int64)
        self.xd = np.zeros(n_vars, dtype=np.int64)
        self.vals = np.zeros(N_ACTIONS, dtype=np.float64)
        self.largest_scope = max(len(s) for s in all_scopes[n_factors:])

    def nbytes(self) -> int:
        """Bytes of the plan and its workspaces."""
        return sum(
            a.nbytes for a in (self.fscope, self.steps, self.smap, self.final, self.ws, self.choice)
        )

    def _check(self, values) -> np.ndarray:
        values = np.ascontiguousarray(values, dtype=np.float64)
        if values.shape != (self.n_init,):
            raise ValueError(f"values: shape {values.shape} is not allowed; need ({self.n_init},)")
        return values

    def maximize(
        self, values, rng: np.random.Generator | None = None, lowest_ties: bool = True
    ) -> tuple[float, np.ndarray]:
        """(max_a Σ_f values_f(a), a maximizing joint action)."""
        values = self._check(values)
        rng = np.random.default_rng(0) if rng is None else rng
        best = ve_max(
            values, self.n_init, self.fscope, self.steps, self.smap, self.final, self.ws,
            self.choice, self.xd, self.vals,
        )  # fmt: skip
        actions = np.zeros(self.n_vars, dtype=np.int64)
        if lowest_ties:
            ve_argmax(self.fscope, self.steps, self.choice, self.xd, actions)
        else:
            ve_argmax_random(
                self.fscope, self.steps, self.smap, self.ws, self.xd, self.vals, actions, rng
            )
        return float(best), actions

    def log_partition(self, values, tau: float = 1.0) -> float:
        """log Σ_a exp(Σ_f values_f(a) / τ)."""
        values = self._check(values)
        return float(
            ve_logsumexp(
                values, 1.0 / tau, self.n_init, self.fscope, self.steps, self.smap, self.final,
                self.ws, self.choice, self.xd, self.vals,
            )
        )  # fmt: skip

    def sample(self, values, tau: float, rng: np.random.Generator) -> np.ndarray:
        """A joint action drawn from p(a) ∝ exp(Σ_f values_f(a) / τ)."""
        self.log_partition(values, tau)
        actions = np.zeros(self.n_vars, dtype=np.int64)
        ve_sample(self.fscope, self.steps, self.smap, self.ws, self.xd, self.vals, actions, rng)
        return actions

    def value(self, values, actions) -> float:
        """Σ_f values_f(a) for one joint action."""
        values = self._check(values)
        return float(
            factored_value(
                values, self.fscope, len(self.scopes), np.asarray(actions, dtype=np.int64)
            )
        )
