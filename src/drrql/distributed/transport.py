"""The transport: :mod:`multiprocessing.connection` listeners and clients, one per endpoint.

Every endpoint (the coordinator, the environment, each robot) listens on an address — a Unix
socket on one machine, TCP between machines — and keeps one client connection to each endpoint
it sends to, opened on first use. A reader thread per incoming connection moves whole messages
into the endpoint's inbox; one connection per (sender, receiver) pair keeps each sender's
messages in order. Each connection is authenticated with the run's key (HMAC challenge of
:mod:`multiprocessing.connection`). Every message sent is counted by kind with its size in
bytes (:class:`drrql.distributed.messages.Counts`); heartbeats are counted apart.
"""

from __future__ import annotations

import contextlib
import faulthandler
import queue
import signal
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Client, Connection, Listener
from typing import Any

from .messages import Counts, Msg, decode, encode


def member_process_signals() -> None:
    """A member process's signals: ``kill -USR1 PID`` prints its threads' stacks, and Ctrl-C,
    which reaches the whole process group, is left to the coordinator, which stops the team (a
    member stops when told, or when the coordinator is gone)."""
    faulthandler.register(signal.SIGUSR1)
    if threading.current_thread() is threading.main_thread():  # a Ray actor's may not be
        signal.signal(signal.SIGINT, signal.SIG_IGN)


Address = Any  # a Unix socket path (str) or a (host, port) pair
#: Connection attempts (0.02 s apart) before a peer counts as gone.
CONNECT_TRIES = 25


def node_address() -> tuple[str, int]:
    """A TCP address on this machine's address in its Ray cluster (any free port)."""
    import ray

    return (ray.util.get_node_ip_address(), 0)


class Endpoint:
    """One process's mailbox: listens on ``address`` (``"tcp"``: :func:`node_address`);
    :meth:`send` and :meth:`recv`."""

    def __init__(self, name: str, address: Address, authkey: bytes) -> None:
        if address == "tcp":
            address = node_address()
        self.name = name
        self.authkey = authkey
        family = "AF_UNIX" if isinstance(address, str) else "AF_INET"
        self.listener = Listener(address, family=family, authkey=authkey, backlog=64)
        self.address: Address = self.listener.address
        self.directory: dict[str, Address] = {}
        self.inbox: queue.SimpleQueue[Msg] = queue.SimpleQueue()
        self.counts = Counts()
        self.heartbeats = 0
        self.lost = 0
        #: When a list: every message sent is logged as (time, src, dst, kind, job, episode,
        #: step, bytes).
        self.log: list[tuple[Any, ...]] | None = None
        self._out: dict[str, Connection] = {}
        self._seq = 0
        self._lock = threading.Lock()
        self._closed = False
        #: Called with each message about to be sent; returns the messages to send instead
        #: (fault injection in tests; None: the message itself).
        self.tamper: Callable[[str, Msg], list[Msg]] | None = None
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._closed:
            try:
                conn = self.listener.accept()
            except (OSError, EOFError, ValueError):
                if self._closed:
                    return
                continue
            except Exception:  # a failed handshake (wrong key): ignore that client
                continue
            threading.Thread(target=self._read, args=(conn,), daemon=True).start()

    def _read(self, conn: Connection) -> None:
        try:
            while True:
                self.inbox.put(decode(conn.recv_bytes()))
        except (EOFError, OSError):
            conn.close()

    def next_seq(self) -> int:
        """A fresh sequence number of this sender."""
        with self._lock:
            self._seq += 1
            return self._seq

    def make(self, kind: str, job: int, episode: int, step: int, body: Any) -> Msg:
        """A message from this endpoint."""
        return Msg(kind, self.name, job, episode, step, self.next_seq(), body)

    def send(self, dst: str, msg: Msg) -> None:
        """Send ``msg`` to endpoint ``dst`` (connecting first if needed); counts it. A message
        to an endpoint that is gone is counted in :attr:`lost` (the failure detector and the
        restart deal with the peer)."""
        out = [msg] if self.tamper is None else self.tamper(dst, msg)
        for m in out:
            data = encode(m)
            with self._lock:
                if m.kind == "heartbeat":
                    self.heartbeats += 1
                else:
                    self.counts.add(m.kind, len(data))
                    if self.log is not None:
                        self.log.append(
                            (
                                time.time(),
                                self.name,
                                dst,
                                m.kind,
                                m.job,
                                m.episode,
                                m.step,
                                len(data),
                            )
                        )
                try:
                    conn = self._out.get(dst) or self._connect(dst)
                    conn.send_bytes(data)
                except OSError:
                    self._out.pop(dst, None)
                    self.lost += 1

    def _connect(self, dst: str) -> Connection:
        address = self.directory[dst]
        family = "AF_UNIX" if isinstance(address, str) else "AF_INET"
        conn: Connection | None = None
        for attempt in range(CONNECT_TRIES):
            try:
                conn = Client(address, family=family, authkey=self.authkey)
                break
            except (ConnectionRefusedError, FileNotFoundError):
                if attempt == CONNECT_TRIES - 1:
                    raise
                time.sleep(0.02)
        assert conn is not None
        self._out[dst] = conn
        return conn

    def forget(self, dst: str) -> None:
        """Close the connection to ``dst`` (it was replaced: the next send reconnects)."""
        with self._lock:
            conn = self._out.pop(dst, None)
        if conn is not None:
            conn.close()

    def recv(self, timeout: float | None = None) -> Msg | None:
        """The next message, or None after ``timeout`` seconds."""
        try:
            return self.inbox.get(timeout=timeout)
        except queue.Empty:
            return None

    def close(self) -> None:
        """Stop listening and close every connection."""
        self._closed = True
        for conn in list(self._out.values()):
            conn.close()
        self._out.clear()
        self.listener.close()


def heartbeat_thread(endpoint: Endpoint, dst: str, interval: float) -> threading.Thread:
    """Start a daemon thread that sends a heartbeat to ``dst`` every ``interval`` seconds."""

    def beat() -> None:
        while not endpoint._closed:
            with contextlib.suppress(OSError, KeyError, EOFError):
                endpoint.send(dst, endpoint.make("heartbeat", 0, 0, 0, None))
            time.sleep(interval)

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    return thread
