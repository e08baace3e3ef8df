"""Message bus: delay in periods, seeded loss, stale plans kept, neighbour graph enforced."""

import numpy as np
import pytest

from mjformation.comms import CommsError, MessageBus, all_to_all
from mjformation.mpc import NeighbourPlan

TS = 0.02


def _plan(sender: int, k: int) -> NeighbourPlan:
    """Plan of ``sender`` made in period ``k``; its first row encodes (sender, k)."""
    return NeighbourPlan(sender, k * TS, np.full((3, 3), 100.0 * sender + k))


def _stamps(plans: list[NeighbourPlan]) -> dict[int, int]:
    return {p.sender: round(p.stamp / TS) for p in plans}


def test_no_delay_delivers_in_the_same_period() -> None:
    bus = MessageBus(3)
    for i in range(3):
        bus.send(_plan(i, 0))
    assert _stamps(bus.receive(0, 0.0)) == {1: 0, 2: 0}
    assert [p.sender for p in bus.receive(2, 0.0)] == [0, 1]


def test_delay_holds_messages_for_whole_periods() -> None:
    bus = MessageBus(2, delay_periods=3)
    seen = []
    for k in range(8):
        bus.send(_plan(0, k))
        seen.append(_stamps(bus.receive(1, k * TS)).get(0))
    assert seen == [None, None, None, 0, 1, 2, 3, 4]


def test_lost_messages_leave_the_stale_plan_in_place() -> None:
    bus = MessageBus(2, loss_probability=0.5, seed=1)
    held = []
    for k in range(200):
        bus.send(_plan(1, k))
        held.append(_stamps(bus.receive(0, k * TS)).get(1, -1))
    delivered = [k for k, h in enumerate(held) if h == k]
    # what is held is always the newest delivered plan, never a newer undelivered one
    for k, h in enumerate(held):
        assert h == max([d for d in delivered if d <= k], default=-1)
    assert bus.lost == 200 - len(delivered)
    assert 0.4 < bus.lost / bus.sent < 0.6  # 200 Bernoulli(0.5): 3.5 sigma band


def test_loss_is_reproducible_by_seed() -> None:
    def pattern(seed: int) -> list[int]:
        bus = MessageBus(3, loss_probability=0.2, seed=seed)
        out = []
        for k in range(100):
            for i in range(3):
                bus.send(_plan(i, k))
            out.append(
                sum(_stamps(bus.receive(i, k * TS)).get(j, -1) for i in range(3) for j in range(3))
            )
        return out

    assert pattern(5) == pattern(5)
    assert pattern(5) != pattern(6)


def test_loss_rate_matches_the_probability() -> None:
    bus = MessageBus(3, loss_probability=0.2, seed=0)
    for k in range(1000):
        for i in range(3):
            bus.send(_plan(i, k))
    assert bus.sent == 6000
    assert bus.lost / bus.sent == pytest.approx(0.2, abs=0.02)  # sigma = 0.005


def test_no_vehicle_hears_a_non_neighbour() -> None:
    chain = ((1,), (0, 2), (1,))
    bus = MessageBus(3, neighbours=chain)
    for k in range(5):
        for i in range(3):
            bus.send(_plan(i, k))
        for i in range(3):
            assert sorted(_stamps(bus.receive(i, k * TS))) == list(chain[i])


def test_directed_graph() -> None:
    bus = MessageBus(2, neighbours=((1,), ()))  # 0 hears 1, 1 hears nobody
    bus.send(_plan(0, 0))
    bus.send(_plan(1, 0))
    assert _stamps(bus.receive(0, 0.0)) == {1: 0}
    assert bus.receive(1, 0.0) == []


def test_all_to_all() -> None:
    assert all_to_all(3) == ((1, 2), (0, 2), (0, 1))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"delay_periods": -1},
        {"loss_probability": 1.0},
        {"neighbours": ((1,), (1,))},
        {"neighbours": ((1,),)},
        {"neighbours": ((2,), (0,))},
    ],
)
def test_bad_configuration_is_rejected(kwargs) -> None:
    with pytest.raises(CommsError):
        MessageBus(2, **kwargs)


def test_sender_must_be_a_vehicle() -> None:
    with pytest.raises(CommsError, match="sender 2"):
        MessageBus(2).send(_plan(2, 0))


def test_announce_reaches_every_listener_at_once_despite_loss() -> None:
    """The pre-flight rest plans (docs/safety.md): delivered before the first period, never
    lost, even on a bus that loses almost everything."""
    bus = MessageBus(3, delay_periods=3, loss_probability=0.99, seed=1, control_period=0.02)
    for i in range(3):
        bus.announce(NeighbourPlan(i, 0.0, np.array([[float(i), 0.0, 0.0]])))
    for i in range(3):
        heard = bus.receive(i, 0.0)
        assert sorted(p.sender for p in heard) == [j for j in range(3) if j != i]
    assert bus.lost == 0


def _held_from_1(relay: bool, loss: float, n: int = 6, periods: int = 400) -> list[int]:
    """Send period of the plan vehicle 0 holds from vehicle 1 each period (-1: none), ``n``
    vehicles all-to-all, one period of delay, every vehicle sending every period."""
    bus = MessageBus(n, delay_periods=1, loss_probability=loss, seed=3, relay=relay)
    held = []
    for k in range(periods):
        inboxes = [bus.receive(i, k * TS) for i in range(n)]
        for plan in inboxes[0]:
            assert plan.positions[0, 0] == 100.0 * plan.sender + round(plan.stamp / TS)
        held.append(_stamps(inboxes[0]).get(1, -1))
        for i in range(n):
            bus.send(_plan(i, k))
    return held


def test_relays_refresh_what_a_lost_link_left_stale() -> None:
    """Same loss draws with and without relays (p = 0.5, six vehicles): vehicle 0 never holds
    an older plan of vehicle 1 with them, and holds one more than two periods old (both direct
    copies that could be in lost) far less often: a relayed copy comes a hop later through any of
    the four others; a relayed plan is the one its sender made, with its own stamp (payload)."""
    direct, relayed = _held_from_1(False, 0.5), _held_from_1(True, 0.5)
    assert all(r >= d for r, d in zip(relayed, direct, strict=True))
    stale_direct = sum(k - h > 2 for k, h in enumerate(direct))
    stale_relayed = sum(k - h > 2 for k, h in enumerate(relayed))
    # direct: 0.5^2 of 400 = 100 expected (sd 9); relayed: times (1 - 0.5^2)^4 = 0.32 more
    assert stale_direct > 70
    assert stale_relayed < 0.6 * stale_direct


def test_relays_change_nothing_without_loss() -> None:
    assert _held_from_1(True, 0.0) == _held_from_1(False, 0.0) == [-1, *range(399)]


def test_a_relayed_announcement_never_replaces_the_first_broadcast() -> None:
    """The pre-flight announcement is stamped a period before the first broadcast (as the
    simulation sends it): vehicle 1 holds vehicle 0's period-0 broadcast, not the announcement
    that vehicle 2 relays after it."""
    bus = MessageBus(3, relay=True)
    for i in range(3):
        bus.announce(NeighbourPlan(i, -TS, np.full((3, 3), -1.0)))
    for i in range(3):
        bus.receive(i, 0.0)
    for i in range(3):
        bus.send(_plan(i, 0))
    held = {p.sender: p for p in bus.receive(1, TS)}
    assert held[0].positions[0, 0] == 0.0  # _plan(0, 0), not the announcement's -1
