"""The messages of the distributed learner and the rules that accept or reject them.

Every message is a :class:`Msg`: its kind, its sender, the job (one command of the
coordinator: a batch of training episodes or one evaluation episode), the episode and the step
it belongs to, the sender's sequence number and a body. The kinds are those the paper names
(:data:`PAPER_KINDS`), the actuation of a move (``action``, robot → environment) and the
deployment's own control traffic (:data:`CONTROL_KINDS`).

A receiver passes every message that belongs to a step through a :class:`Gate`, which rejects —
and counts by reason — a message that arrives twice (``duplicate``), one from a robot whose turn
it is not (``out_of_turn``) and one for a step the receiver has already passed (``late``).
"""

from __future__ import annotations

import pickle
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

#: The messages the paper names: the state and reward broadcast after each local move, the turn
#: hand-over, the communicating variant's value message and the composition messages (Eq. 15).
PAPER_KINDS = ("observation", "turn", "value", "compose")
#: A robot's move, sent to the environment (the physical act itself on a real robot).
ACTION_KINDS = ("action",)
#: The deployment's own traffic: commands and replies between the coordinator and the team, the
#: turn-order agreement and the liveness heartbeats.
CONTROL_KINDS = ("command", "reply", "agreement", "heartbeat")
KINDS = PAPER_KINDS + ACTION_KINDS + CONTROL_KINDS
#: Why a Gate rejects a message.
REJECT_REASONS = ("duplicate", "late", "out_of_turn")


class Msg(NamedTuple):
    """One message (sent as a plain tuple; see :func:`encode`)."""

    kind: str
    src: str
    job: int
    episode: int
    step: int
    seq: int
    body: Any


def encode(msg: Msg) -> bytes:
    """The bytes sent for ``msg`` (a pickled tuple: no class reference on the wire)."""
    return pickle.dumps(tuple(msg), protocol=pickle.HIGHEST_PROTOCOL)


def decode(data: bytes) -> Msg:
    """The message of :func:`encode`'s bytes."""
    return Msg(*pickle.loads(data))


@dataclass
class Counts:
    """Messages and bytes sent, per kind."""

    messages: Counter[str] = field(default_factory=Counter)
    bytes: Counter[str] = field(default_factory=Counter)

    def add(self, kind: str, size: int, copies: int = 1) -> None:
        """Count ``copies`` messages of ``kind`` of ``size`` bytes each."""
        self.messages[kind] += copies
        self.bytes[kind] += size * copies

    def merge(self, other: Counts) -> None:
        """Add another process's counts."""
        self.messages.update(other.messages)
        self.bytes.update(other.bytes)

    def as_dict(self) -> dict[str, dict[str, int]]:
        """Plain dicts, kinds sorted."""
        return {
            "messages": {k: int(self.messages[k]) for k in sorted(self.messages)},
            "bytes": {k: int(self.bytes[k]) for k in sorted(self.bytes)},
        }


def baton_of(state: Mapping[str, Any]) -> tuple[Any, ...]:
    """The compact form of a NumPy bit generator's state that a turn hand-over carries."""
    if state.get("bit_generator") == "PCG64":
        inner = state["state"]
        return ("PCG64", inner["state"], inner["inc"], state["has_uint32"], state["uinteger"])
    return ("state", state)


def state_of(baton: tuple[Any, ...]) -> dict[str, Any]:
    """Inverse of :func:`baton_of`."""
    if baton[0] == "PCG64":
        _, st, inc, has, uint = baton
        return {
            "bit_generator": "PCG64",
            "state": {"state": st, "inc": inc},
            "has_uint32": has,
            "uinteger": uint,
        }
    return dict(baton[1])


class Gate:
    """Accepts each step's message once, from the robot whose turn it is, in order.

    ``position`` is the last (job, episode, step) the receiver consumed, per kind; a message
    before it is ``late`` (unless it is the same message again: ``duplicate``); a message
    whose key (kind, job, episode, step, sender) was already accepted is a ``duplicate``; one
    whose sender is not ``expected`` for its step is ``out_of_turn``. Accepted messages wait in
    :attr:`held` until the receiver takes them with :meth:`take`.
    """

    def __init__(self) -> None:
        self.position: dict[str, tuple[int, int, int]] = {}
        self.seen: set[tuple[str, int, int, int, str]] = set()
        self.held: dict[tuple[str, int, int, int, str], Msg] = {}
        self.rejected: Counter[str] = Counter()

    def offer(self, msg: Msg, expected: str | None) -> bool:
        """Accept (hold) ``msg`` or reject and count it; ``expected`` is the sender whose turn
        the message's step is (None: any sender)."""
        key = (msg.kind, msg.job, msg.episode, msg.step, msg.src)
        if key in self.seen:
            self.rejected["duplicate"] += 1
            return False
        if expected is not None and msg.src != expected:
            self.rejected["out_of_turn"] += 1
            return False
        last = self.position.get(msg.kind)
        if last is not None and (msg.job, msg.episode, msg.step) < last:
            self.rejected["late"] += 1
            return False
        self.seen.add(key)
        self.held[key] = msg
        return True

    def take(self, kind: str, job: int, episode: int, step: int, src: str | None) -> Msg | None:
        """The held message of that key (consumed: the kind's position moves to it), or None;
        ``src`` None: from any sender."""
        if src is None:
            src = next((k[4] for k in self.held if k[:4] == (kind, job, episode, step)), "")
        msg = self.held.pop((kind, job, episode, step, src), None)
        if msg is not None:
            self.position[kind] = max(self.position.get(kind, (-1, -1, -1)), (job, episode, step))
        return msg

    def forget_before(self, job: int) -> None:
        """Drop the memory of jobs before ``job`` (their messages are late from now on)."""
        self.seen = {k for k in self.seen if k[1] >= job}
        self.held = {k: m for k, m in self.held.items() if k[1] >= job}
