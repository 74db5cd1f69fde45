"""A lossy UDP relay between the HIL truth and flight processes, for link tests and benchmarks:
it forwards every datagram both ways and, from a seeded generator, drops, duplicates and holds
back (reorders) a fraction of them, or delays them. Loopback only; it stops with :meth:`close`.

The truth connects to the relay's port instead of the flight process's; the relay sends to the
flight process from its own socket, so the flight side sees one peer (the relay).
"""

from __future__ import annotations

import heapq
import select
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np


@dataclass
class RelayStats:
    """What the relay did to the datagrams it saw."""

    forwarded: int = 0
    dropped: int = 0
    duplicated: int = 0
    reordered: int = 0
    by_direction: dict = field(default_factory=lambda: {"to_flight": 0, "to_truth": 0})


class LossyRelay:
    """Relay between a truth (any loopback sender to :attr:`port`) and a flight process at
    ``("127.0.0.1", flight_port)``.

    Parameters
    ----------
    flight_port : int
    loss, duplicate, reorder : float
        Probabilities per datagram (each direction): dropped; sent twice; held back and sent
        after the next datagram in the same direction.
    delay_s : float
        Upper end of a uniform random delay added to each datagram (0: none).
    seed : int
        Seed of the relay's generator (the same seed, the same faults in the same order).
    """

    def __init__(self, flight_port: int, loss: float = 0.0, duplicate: float = 0.0,
                 reorder: float = 0.0, delay_s: float = 0.0, seed: int = 0) -> None:
        self.flight = ("127.0.0.1", int(flight_port))
        self.loss, self.duplicate, self.reorder, self.delay_s = loss, duplicate, reorder, delay_s
        self.rng = np.random.default_rng(seed)
        self.stats = RelayStats()
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)   # the truth's side
        self._front.bind(("127.0.0.1", 0))
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)    # the flight's side
        self._back.bind(("127.0.0.1", 0))
        self.port = self._front.getsockname()[1]
        self._truth: tuple[str, int] | None = None
        self._held: dict[str, bytes | None] = {"to_flight": None, "to_truth": None}
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy-relay", daemon=True)
        self._thread.start()

    def _emit(self, direction: str, data: bytes) -> None:
        due = time.monotonic() + (self.rng.uniform(0.0, self.delay_s) if self.delay_s else 0.0)
        self._n += 1
        heapq.heappush(self._queue, (due, self._n, direction, data))

    def _offer(self, direction: str, data: bytes) -> None:
        self.stats.by_direction[direction] += 1
        r = self.rng.random(3)
        if r[0] < self.loss:
            self.stats.dropped += 1
            return
        held = self._held[direction]
        if held is None and r[2] < self.reorder:
            self._held[direction] = data
            self.stats.reordered += 1
            return
        self._emit(direction, data)
        if r[1] < self.duplicate:
            self.stats.duplicated += 1
            self._emit(direction, data)
        if held is not None:                      # the held-back one goes after this one
            self._held[direction] = None
            self._emit(direction, held)

    def _flush_due(self) -> None:
        now = time.monotonic()
        while self._queue and self._queue[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._queue)
            try:
                if direction == "to_flight":
                    self._back.sendto(data, self.flight)
                elif self._truth is not None:
                    self._front.sendto(data, self._truth)
                self.stats.forwarded += 1
            except OSError:
                pass

    def _run(self) -> None:
        while not self._stop.is_set():
            wait = 0.01
            if self._queue:
                wait = max(0.0, min(wait, self._queue[0][0] - time.monotonic()))
            ready, _, _ = select.select([self._front, self._back], [], [], wait)
            for sock in ready:
                try:
                    data, sender = sock.recvfrom(65536)
                except OSError:
                    continue
                if sock is self._front:
                    self._truth = sender
                    self._offer("to_flight", data)
                else:
                    self._offer("to_truth", data)
            self._flush_due()

    def close(self) -> None:
        """Stop relaying and close both sockets."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._front.close()
        self._back.close()
