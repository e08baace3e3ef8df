"""The collector's full sweeps skip what was alive when a control period began."""

from __future__ import annotations

import gc
import weakref

import pytest

from mjformation.config import load_scenario
from mjformation.heap import frozen_heap
from mjformation.sim import Simulation


class _Node:
    def __init__(self) -> None:
        self.other: _Node | None = None


def _cycle() -> weakref.ref[_Node]:
    """A two-object reference cycle, already unreachable; a weak reference to one object."""
    a, b = _Node(), _Node()
    a.other, b.other = b, a
    return weakref.ref(a)


def test_a_sweep_inside_skips_older_objects_and_collects_them_after() -> None:
    """A cycle made unreachable before the block survives a full sweep inside it (it is not
    walked) and is collected by the first sweep after it; one made inside is collected."""
    gc.collect()
    gc.disable()  # only the explicit sweeps below
    try:
        old = _cycle()
        with frozen_heap():
            with frozen_heap():  # nested: still frozen after the inner block
                pass
            assert gc.get_freeze_count() > 0
            young = _cycle()
            gc.collect()
            assert old() is not None
            assert young() is None
        assert gc.get_freeze_count() == 0
        gc.collect()
        assert old() is None
    finally:
        gc.enable()


def test_a_simulation_period_runs_with_the_heap_frozen(monkeypatch: pytest.MonkeyPatch) -> None:
    """Inside ``Simulation.step`` (planning and physics) the objects alive when the period began
    are frozen; after it nothing is."""
    sim = Simulation(load_scenario("paper").with_overrides(duration=0.1, settle_s=0.0))
    frozen: list[int] = []
    plan = sim._plan
    monkeypatch.setattr(
        sim, "_plan", lambda *a: (frozen.append(gc.get_freeze_count()), plan(*a))[1]
    )
    sim.step()
    assert frozen and frozen[0] > 1000
    assert gc.get_freeze_count() == 0
