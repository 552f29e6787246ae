"""The manifest's ``messages`` object: what the team sent, per kind, per local move and per
composed joint action, against the paper's claims (docs/distributed.md)."""

from __future__ import annotations

from typing import Any

#: The paper's claims: messages between robots per local move (communication-free: none;
#: communicating: one value message) and per composed joint action (O(N)).
PAPER_CLAIMS = {
    "per_local_move": "0 (communication-free, Eq. 12) or 1 (communicating): O(1)",
    "per_composed_joint_action": "O(N) (Eq. 15)",
}


def _ratio(count: int, units: int) -> float:
    return round(count / units, 6) if units else 0.0


def section(stats: dict[str, Any], n: int, unit: str) -> dict[str, Any]:
    """Counts, bytes and per-unit rates of one kind of job (``unit``: what one step is)."""
    counts = stats["counts"]
    messages = {k: int(v) for k, v in sorted(counts.messages.items()) if v}
    size = {k: int(counts.bytes[k]) for k in messages}
    units = int(stats["units"])
    per = {k: _ratio(v, units) for k, v in messages.items()}
    between_robots = sum(messages.get(k, 0) for k in ("turn", "value", "compose"))
    out = {
        unit + "s": units,
        "episodes": int(stats["episodes"]),
        "messages": messages,
        "bytes": size,
        f"per_{unit}": per,
        f"broadcasts_per_{unit}": _ratio(messages.get("observation", 0) // max(n, 1), units),
        f"robot_to_robot_per_{unit}": _ratio(between_robots, units),
        "bytes_per_episode": _ratio(sum(size.values()), int(stats["episodes"])),
    }
    if unit == "local_move":
        out["value_messages_per_local_move"] = per.get("value", 0.0)
    else:
        out["compose_messages_per_joint_action"] = per.get("compose", 0.0)
    return out


def messages_summary(team: Any, local_moves: int) -> dict[str, Any]:
    """The ``messages`` object of a team's run (committed jobs only: a job run again after a
    restart counts once; faults are reported apart, under ``faults``)."""
    n = team.n
    out: dict[str, Any] = {"robots": n, "paper": PAPER_CLAIMS}
    if "training" in team.stats:
        out["training"] = section(team.stats["training"], n, "local_move")
    if "round_robin_evaluation" in team.stats:
        out["round_robin_evaluation"] = section(
            team.stats["round_robin_evaluation"], n, "local_move"
        )
    if "composed_evaluation" in team.stats:
        out["composed_evaluation"] = section(team.stats["composed_evaluation"], n, "joint_action")
    rejected = team.rejected_total()
    if rejected or team.restarts:
        out["faults"] = {"rejected": rejected, "restarts": team.restarts}
    return out
