"""Fuzz worker: loads scenario texts from stdin and runs each for two control periods.

Run as a script by ``tests/test_fuzz.py``, once for many cases (an import per case would cost
more than the cases). Protocol: one JSON line per case in (``{"text": ...}``), one JSON line
out (``{"outcome": "rejected" | "ran" | "error", "detail": ...}``). The address space is capped
with ``RLIMIT_AS`` (argv[1], bytes) so a memory blow-up is a MemoryError, not a dead machine.
"""

import json
import resource
import sys
import tempfile
import traceback
import warnings
from pathlib import Path


def _case(text: str, folder: Path) -> dict[str, str]:
    from mjformation.config import ScenarioError, load_scenario
    from mjformation.sim import Simulation

    path = folder / "case.toml"
    path.write_text(text, encoding="utf-8")
    try:
        scenario = load_scenario(path)
    except ScenarioError as exc:
        return {"outcome": "rejected", "detail": str(exc)}
    sim = Simulation(scenario)
    sim.run(2 * scenario.control_period, progress=False)
    return {"outcome": "ran", "detail": f"t = {sim.time} s"}


def main() -> None:
    cap = int(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    warnings.filterwarnings("error", category=RuntimeWarning, module="mjformation")
    import mjformation.sim  # noqa: F401  (import once, before the first case)

    print(json.dumps({"outcome": "ready"}), flush=True)
    with tempfile.TemporaryDirectory() as folder:
        for line in sys.stdin:
            try:
                answer = _case(json.loads(line)["text"], Path(folder))
            except BaseException as exc:  # everything else is a finding, reported to the test
                lines = traceback.format_exception(exc)
                answer = {"outcome": "error", "detail": "".join(lines[-6:])}
            print(json.dumps(answer), flush=True)


if __name__ == "__main__":
    main()
