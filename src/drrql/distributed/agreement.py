"""Turn-order agreement: a two-phase commit over the sorted robot identifiers.

The round-robin order is the robots' identifiers (R1 … RN, by hose position) in sorted order;
what the robots must agree on is who is in the team (each member's identifier and incarnation)
and so the order. An agreement round has an *epoch*; it runs again, with a higher epoch,
whenever a robot process is replaced.

1. **announce** — every member sends ``hello(epoch, id, incarnation)`` to every other member.
2. **vote** — a member that has heard every member sends ``vote(epoch, order, members)`` to the
   *leader*, the member with the lowest identifier (the bully rule: every member knows it
   without an election message, as the membership is given).
3. **commit** — the leader, once every member's vote names the same members, sends
   ``commit(epoch, order, members)`` to every member, the environment and the coordinator; each
   adopts the order. Members that vote differently make the leader wait for the next epoch.

Tolerated: message loss and duplication (hello and vote are sent again every
:data:`RETRY_SECONDS` until the commit arrives; messages of another epoch and repeats are
ignored) and crash faults (a member that crashes before the commit stalls the round; the
coordinator's failure detector notices, replaces it and starts a new epoch). Not tolerated:
Byzantine members (a member that lies about its identifier or votes for an order it did not
see) and partitions that last (the round waits for every member: the task needs them all).
"""

from __future__ import annotations

import time
from typing import Any

from .messages import Msg

#: Seconds between retransmissions of hello and vote while a round is open.
RETRY_SECONDS = 0.2
PROTOCOL_NAME = "two-phase commit over sorted identifiers (leader: lowest identifier)"


class Agreement:
    """One robot's side of the agreement (``robot`` has ``name``, ``send`` and ``order``)."""

    def __init__(self, robot: Any) -> None:
        self.robot = robot
        self.epoch = -1
        self.members: dict[str, int] = {}
        self.heard: dict[str, int] = {}
        self.votes: dict[str, tuple[Any, ...]] = {}
        self.open = False
        self.next_retry = float("inf")
        self.committed: tuple[int, list[str], list[Any]] | None = None

    def start(self, epoch: int, members: list[tuple[str, int]]) -> None:
        """Open round ``epoch`` with the given members ((identifier, incarnation) pairs)."""
        self.request = self.robot.request  # the coordinator's command, answered at the commit
        self.epoch = epoch
        self.members = dict(members)
        self.heard = {self.robot.name: self.members[self.robot.name]}
        self.votes = {}
        self.open = True
        self.retry()

    @property
    def leader(self) -> str:
        return min(self.members, key=_sort_key)

    def view(self) -> tuple[list[str], list[tuple[str, int]]]:
        """The order and the members this robot has heard."""
        order = sorted(self.heard, key=_sort_key)
        return order, [(name, self.heard[name]) for name in order]

    def retry_in(self) -> float | None:
        """Seconds to wait for a message before retransmitting (None: nothing open)."""
        if not self.open:
            return None
        return max(0.0, self.next_retry - time.monotonic())

    def retry(self) -> None:
        """Send (again) what this round needs from this robot."""
        if not self.open:
            return
        me = self.robot.name
        for name in self.members:
            if name != me:
                self._send(name, ("hello", self.epoch, me, self.members[me]))
        if len(self.heard) == len(self.members):
            order, members = self.view()
            self._send(self.leader, ("vote", self.epoch, order, members, me))
        self.next_retry = time.monotonic() + RETRY_SECONDS

    def _send(self, dst: str, body: tuple[Any, ...]) -> None:
        if dst == self.robot.name:
            self.receive(self.robot.ep.make("agreement", self.epoch, 0, 0, body))
        else:
            self.robot.ep.send(dst, self.robot.ep.make("agreement", self.epoch, 0, 0, body))

    def receive(self, msg: Msg) -> None:
        """Handle one agreement message."""
        kind, epoch = msg.body[0], msg.body[1]
        if kind == "commit":
            if epoch >= self.epoch:
                self.epoch = epoch
                self.robot.order = list(msg.body[2])
                self.committed = (epoch, list(msg.body[2]), msg.body[3])
                self.open = False
                self.robot.reply("agreed", (epoch, list(msg.body[2])), request=self.request)
            return
        if kind == "vote" and self.committed is not None and self.committed[0] == epoch:
            if self.robot.name == self.leader:  # the voter missed the commit: send it again
                self._send(msg.body[4], ("commit", epoch, self.committed[1], self.committed[2]))
            return
        if epoch != self.epoch or not self.open:
            return
        if kind == "hello":
            _, _, name, incarnation = msg.body
            if self.members.get(name) != incarnation or name in self.heard:
                return
            self.heard[name] = incarnation
            # answer at once, so that a member whose hello was lost hears from us too
            self._send(name, ("hello", self.epoch, self.robot.name, self.members[self.robot.name]))
            if len(self.heard) == len(self.members):
                self.retry()
        elif kind == "vote" and self.robot.name == self.leader:
            _, _, order, members, voter = msg.body
            self.votes[voter] = (tuple(order), tuple(map(tuple, members)))
            if len(self.votes) == len(self.members) and len(set(self.votes.values())) == 1:
                order, members = next(iter(self.votes.values()))
                body = ("commit", self.epoch, list(order), [list(m) for m in members])
                for name in (*self.members, "env", "coordinator"):
                    self._send(name, body)


def _sort_key(name: str) -> tuple[int, str]:
    """Identifiers sort by their number (R2 before R10)."""
    digits = "".join(ch for ch in name if ch.isdigit())
    return (int(digits) if digits else 0, name)
