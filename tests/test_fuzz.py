"""Mutated built-in scenario files: each is a ScenarioError or a clean run, never another
exception, a hang or a memory blow-up.

Hypothesis mutates the raw TOML documents of the built-in files (keys dropped, values out of
range, types swapped, huge and tiny numbers, tables replaced). A long-lived worker process
(``tests/fuzz_worker.py``) loads each case, builds the Simulation and runs two control periods
under an address-space cap; a case that outlives :data:`CASE_TIMEOUT_S` is a hang.
"""

from __future__ import annotations

import json
import math
import os
import select
import subprocess
import sys
import tomllib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mjformation.config import SCENARIO_DIR, builtin_scenarios
from mjformation.scenario.source import read_document

WORKER = Path(__file__).with_name("fuzz_worker.py")
MEMORY_CAP = 3 * 1024**3
"""Address-space cap of the worker (B): a built-in run maps ~0.7 GB."""
CASE_TIMEOUT_S = 30.0
"""Wall time of one case (load, build, two periods) beyond which it counts as a hang; a clean
case takes well under a second on an idle machine."""
DOCS = {
    name: tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text()) for name in builtin_scenarios()
}
DOCS |= {f"{n} (merged)": read_document(SCENARIO_DIR / f"{n}.toml") for n in builtin_scenarios()}
"""The files as written (derived ones with ``extends``) and with their bases merged in."""

SPECIAL = [1e308, -1e308, 1e-308, 5e-324, 0.0, -0.0, -1.0, 1e9, -1e9, 1e-9, math.nan, math.inf]
SPECIAL += [0, 1, -1, 2, 3, 7, 100_000, 2**31, 2**63, 10**30, -(10**30)]
SCALES = [1e-12, 1e-3, 0.1, 0.5, -1.0, 2.0, 10.0, 1e3, 1e12]


class Worker:
    """The worker process; restarted after a hang or a death."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen[str] | None = None

    def _start(self) -> subprocess.Popen[str]:
        env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
        proc = subprocess.Popen(
            [sys.executable, str(WORKER), str(MEMORY_CAP)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            env=env,
        )
        assert self._read(proc, 120.0) == {"outcome": "ready"}
        return proc

    @staticmethod
    def _read(proc: subprocess.Popen[str], timeout: float) -> dict[str, str] | None:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], timeout)
        line = proc.stdout.readline() if ready else ""
        return json.loads(line) if line else None

    def run(self, text: str) -> dict[str, str]:
        if self.proc is None or self.proc.poll() is not None:
            self.proc = self._start()
        assert self.proc.stdin is not None
        self.proc.stdin.write(json.dumps({"text": text}) + "\n")
        self.proc.stdin.flush()
        answer = self._read(self.proc, CASE_TIMEOUT_S)
        if answer is None:
            self.close()
            return {"outcome": "hang or death", "detail": f"no answer within {CASE_TIMEOUT_S} s"}
        return answer

    def close(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None


@pytest.fixture(scope="module")
def worker() -> Iterator[Worker]:
    w = Worker()
    yield w
    w.close()


# ----------------------------------------------------------------- TOML out


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    items = ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items())
    return "{" + items + "}"


def to_toml(doc: dict[str, Any]) -> str:
    """``doc`` as TOML, one top-level key per line (tables inline)."""
    return "".join(f"{json.dumps(k)} = {_toml_value(v)}\n" for k, v in doc.items())


def test_toml_writer_round_trips() -> None:
    for doc in DOCS.values():
        assert tomllib.loads(to_toml(doc)) == doc
    assert len(DOCS) == 8 and "extends" not in DOCS["swap (merged)"]


# ----------------------------------------------------------------- mutations


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    items = node.items() if isinstance(node, dict) else enumerate(node)
    for key, value in items:
        yield (*prefix, key)
        if isinstance(value, dict | list):
            yield from _paths(value, (*prefix, key))


def _copy(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _copy(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy(v) for v in node]
    return node


VALUES = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-(2**64), max_value=2**64),
    st.booleans(),
    st.sampled_from(["", "wide", "paper", "all", "spiral", "gusts", "x" * 10]),
    st.just([]),
    st.just({}),
    st.lists(st.sampled_from(SPECIAL), max_size=4),
)


def _swap_type(value: Any) -> Any:
    if isinstance(value, dict):
        return list(value.values())
    if isinstance(value, list):
        return value[0] if value else {}
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, int | float):
        return str(value)
    return [value]


SECTIONS: list[tuple[str, Any]] = [
    (
        "disturbances",
        {"type": "gusts", "max_force": 1.0, "mean_interval": 0.5, "gust_duration": 0.2},
    ),
    ("disturbances", {"type": "constant", "vehicles": [0], "force": [0.5, 0.0, 0.0]}),
    ("rotor_faults", {"vehicle": 0, "rotor": 1, "thrust_scale": 0.8}),
    ("sensors", {"position_noise": 0.01, "velocity_noise": 0.02}),
    ("solver", {"node_solver": "osqp", "compute_budget": 0.02, "deterministic": False}),
    ("video", {"width": 320, "height": 240, "fps": 24, "camera": "follow"}),
    ("comms", {"delay_periods": 2, "loss_probability": 0.3, "neighbours": [[1], [0, 2], [1]]}),
]
"""Sections the built-in files lack, inserted so that their values get mutated too."""


def _insert(doc: dict[str, Any], data: st.DataObject) -> str:
    key, section = data.draw(st.sampled_from(SECTIONS))
    section = _copy(section)
    if key in ("disturbances", "rotor_faults"):
        doc[key] = [*doc.get(key, []), section]
    else:
        doc[key] = section
    return f"insert {key}"


def _mutate(doc: dict[str, Any], data: st.DataObject) -> str:
    if data.draw(st.integers(0, 4)) == 0:
        return _insert(doc, data)
    paths = list(_paths(doc))
    path = data.draw(st.sampled_from(paths))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    key, value = path[-1], parent[path[-1]]
    kind = data.draw(st.sampled_from(["drop", "replace", "scale", "swap"]))
    if kind == "drop":
        del parent[key]
    elif kind == "replace":
        parent[key] = data.draw(VALUES)
    elif kind == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
        factor = data.draw(st.sampled_from(SCALES))
        parent[key] = (
            type(value)(value * factor) if isinstance(value, float) else value * int(factor or 1)
        )
    else:
        parent[key] = _swap_type(value)
    return f"{kind} {'.'.join(map(str, path))}"


def _check_case(worker: Worker, data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(sorted(DOCS)))
    doc = _copy(DOCS[name])
    done = [_mutate(doc, data) for _ in range(data.draw(st.integers(1, 3)))]
    answer = worker.run(to_toml(doc))
    assert answer["outcome"] in ("rejected", "ran"), (name, done, answer["detail"])
    if answer["outcome"] == "rejected":  # one line naming the file
        assert "\n" not in answer["detail"] and "case.toml" in answer["detail"], answer


FAST = settings(
    max_examples=100,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@FAST
@given(data=st.data())
def test_mutated_scenarios_are_rejected_or_run(worker: Worker, data: st.DataObject) -> None:
    _check_case(worker, data)


@pytest.mark.slow
@settings(FAST, max_examples=5000)
@given(data=st.data())
def test_mutated_scenarios_are_rejected_or_run_many(worker: Worker, data: st.DataObject) -> None:
    _check_case(worker, data)
