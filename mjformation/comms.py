"""What vehicles tell each other: a message bus with delay, loss and a neighbour graph.

Each control period every vehicle broadcasts its predicted trajectory (a
:class:`mjformation.mpc.NeighbourPlan`). A plan sent in period ``k`` reaches each neighbour in
period ``k + delay_periods`` unless it is lost (independently per receiver, with
``loss_probability``, drawn from a seeded :class:`numpy.random.Generator` in a fixed order, so a
run is reproducible). A receiver keeps the newest plan it got from each neighbour until a newer
one arrives, so after a loss it keeps using the stale one. No vehicle ever receives a plan from a
vehicle outside its neighbour set.

With ``relay`` (the default) a broadcast also carries the newest plan its sender holds from
every other vehicle, as received, original stamp included: a receiver that missed a plan on its
direct link gets it one hop later from any neighbour that heard it. A plan's freshness is its
original send period whichever way it came, so a receiver never holds a plan newer than a
lossless bus would have delivered by then, only less often a stale one; with no loss nothing
changes (a relayed copy is never newer than the direct one). A relayed plan shares its
carrier's fate (one loss draw per receiver and broadcast, as without relays), and is kept only
by receivers that hear its sender. A vehicle sends one plan per period, so two plans of one
sender never share a send period (the pre-flight announcement is stamped before period 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mjformation.errors import FieldError

if TYPE_CHECKING:
    from mjformation.mpc import NeighbourPlan


class CommsError(FieldError):
    """A bad bus configuration or a message that breaks the bus's rules; ``field`` names the
    argument."""


@dataclass(frozen=True)
class Message:
    """A plan in flight.

    Attributes:
        plan: the payload; ``plan.sender`` is the sending vehicle, ``plan.stamp`` the time (s)
            the plan was made.
        sent_period: control period index in which its sender sent it (a relayed copy keeps
            it).
        deliver_period: control period index from which the receiver sees it.
    """

    plan: NeighbourPlan
    sent_period: int
    deliver_period: int


def all_to_all(n: int) -> tuple[tuple[int, ...], ...]:
    """The complete neighbour graph: vehicle ``i`` hears every ``j != i``."""
    return tuple(tuple(j for j in range(n) if j != i) for i in range(n))


class MessageBus:
    """Delayed, lossy broadcast of neighbour plans over a directed neighbour graph.

    Args:
        n: number of vehicles.
        delay_periods: delivery delay in control periods (>= 0).
        loss_probability: probability in [0, 1) that one receiver misses one message.
        seed: seed of the loss draws.
        neighbours: ``neighbours[i]`` = the vehicles whose plans vehicle ``i`` receives;
            None means all-to-all.
        control_period: Ts (s), used to turn stamps into period indices.
        relay: broadcasts carry the newest plans their sender holds from the others.
    """

    def __init__(
        self,
        n: int,
        delay_periods: int = 0,
        loss_probability: float = 0.0,
        seed: int = 0,
        neighbours: Sequence[Sequence[int]] | None = None,
        control_period: float = 0.02,
        relay: bool = True,
    ) -> None:
        if n < 1:
            raise CommsError("n", f"n must be >= 1 vehicle, got {n}", ">= 1")
        if (
            isinstance(delay_periods, bool)
            or not isinstance(delay_periods, int)
            or delay_periods < 0
        ):
            raise CommsError(
                "delay_periods",
                f"delay_periods must be an integer >= 0, got {delay_periods}",
                "an integer >= 0",
            )
        if not isinstance(relay, bool):
            raise CommsError("relay", f"relay must be true or false, got {relay!r}", "a boolean")
        if isinstance(loss_probability, bool) or not 0.0 <= loss_probability < 1.0:
            raise CommsError(
                "loss_probability",
                f"loss_probability must lie in [0, 1), got {loss_probability}",
                "a number in [0, 1)",
            )
        if not control_period > 0.0:
            raise CommsError(
                "control_period", f"control_period must be > 0 s, got {control_period}", "> 0 (s)"
            )
        try:
            graph = all_to_all(n) if neighbours is None else tuple(tuple(s) for s in neighbours)
        except TypeError as err:
            raise CommsError(
                "neighbours",
                f"neighbours must be one list of vehicle indices per vehicle, got {neighbours!r}",
                f'"all" or {n} arrays of neighbour indices (neighbours[i] = the vehicles i hears)',
            ) from err
        if len(graph) != n:
            raise CommsError(
                "neighbours",
                f"neighbours needs one list per vehicle ({n}), got {len(graph)}",
                f'"all" or {n} arrays of neighbour indices (neighbours[i] = the vehicles i hears)',
            )
        for i, heard in enumerate(graph):
            bad = [
                j
                for j in heard
                if isinstance(j, bool) or not isinstance(j, int) or not 0 <= j < n or j == i
            ]
            if bad or len(set(heard)) != len(heard):
                raise CommsError(
                    f"neighbours[{i}]",
                    f"neighbours[{i}] = {list(heard)}: entries must be distinct vehicle indices "
                    f"in 0..{n - 1} other than {i}",
                    f"distinct vehicle indices in 0..{n - 1} other than {i}",
                )
        self.n = n
        self.delay_periods = delay_periods
        self.loss_probability = loss_probability
        self.control_period = control_period
        self.neighbours = graph
        self.relay = relay
        self._listeners = tuple(
            tuple(r for r in range(n) if s in graph[r]) for s in range(n)
        )  # _listeners[s]: receivers of sender s, ascending
        self._rng = np.random.default_rng(seed)
        self._in_flight: list[list[Message]] = [[] for _ in range(n)]
        self._latest: list[dict[int, Message]] = [{} for _ in range(n)]
        self.sent = 0
        self.lost = 0

    def period(self, t: float) -> int:
        """Control period index of time ``t`` (s)."""
        return round(t / self.control_period)

    def send(self, plan: NeighbourPlan) -> None:
        """Broadcast ``plan`` (stamped with the time it was made) to the sender's listeners,
        with the newest plans the sender holds from the others when relaying."""
        if not 0 <= plan.sender < self.n:
            raise CommsError(
                "sender", f"plan.sender {plan.sender} outside 0..{self.n - 1}", f"0..{self.n - 1}"
            )
        k = self.period(plan.stamp)
        deliver = k + self.delay_periods
        message = Message(plan, k, deliver)
        held = self._latest[plan.sender].values() if self.relay else ()
        relayed = [Message(m.plan, m.sent_period, deliver) for m in held]
        for r in self._listeners[plan.sender]:
            self.sent += 1
            if self.loss_probability > 0.0 and self._rng.random() < self.loss_probability:
                self.lost += 1
                continue
            inbox = self._in_flight[r]
            inbox.append(message)
            heard = self.neighbours[r]
            inbox.extend(m for m in relayed if m.plan.sender in heard)

    def announce(self, plan: NeighbourPlan) -> None:
        """Deliver ``plan`` to the sender's listeners at once and without loss: the pre-flight
        exchange of rest positions on the ground, before the lossy link is used."""
        k = self.period(plan.stamp)
        message = Message(plan, k, k)
        for r in self._listeners[plan.sender]:
            self._latest[r][plan.sender] = message

    def receive(self, i: int, t: float) -> list[NeighbourPlan]:
        """The newest plan delivered to vehicle ``i`` by time ``t`` (s) from each neighbour.

        Ordered by sender index; a neighbour that never got through is absent.
        """
        if not 0 <= i < self.n:
            raise CommsError("i", f"vehicle index {i} outside 0..{self.n - 1}", f"0..{self.n - 1}")
        now = self.period(t)
        pending: list[Message] = []
        latest = self._latest[i]
        for message in self._in_flight[i]:
            if message.deliver_period > now:
                pending.append(message)
                continue
            sender = message.plan.sender
            held = latest.get(sender)
            if held is None or message.sent_period >= held.sent_period:
                latest[sender] = message
        self._in_flight[i] = pending
        return [latest[s].plan for s in sorted(latest)]
