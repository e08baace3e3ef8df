"""The ``mjformation`` command: errors, listing, and the summary file's keys."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mjformation.cli import EXIT_USAGE, main
from mjformation.config import builtin_scenarios
from mjformation.summary import SCHEMA_VERSION

SUMMARY_KEYS = {
    "scenario",
    "seed",
    "duration_s",
    "control_steps",
    "contacts",
    "min_clearance_obstacle_m",
    "min_clearance_vehicles_m",
    "max_tilt_deg",
    "max_commanded_tilt_deg",
    "thrust_command_min_n",
    "thrust_command_max_n",
    "formation_rms_error_m",
    "tracking_rms_error_m",
    "settle_s",
    "planning",
    "rules",
    "vehicles",
    "left_arena",
    "wall_time_s",
    "real_time_factor",
}
"""Summary keys of schema version 2 (more may be added; renaming one bumps the version)."""


def test_unknown_scenario_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "no-such-scenario"]) == EXIT_USAGE == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "paper" in err  # names the allowed built-ins


def test_invalid_scenario_file_names_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    source = Path(__file__).resolve().parents[1] / "mjformation" / "scenarios" / "paper.toml"
    bad = tmp_path / "bad.toml"
    bad.write_text(source.read_text().replace("duration = 30.0", "duration = -1.0"))
    assert main(["run", str(bad)]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "bad.toml" in err and "duration" in err


def test_bad_duration_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "paper", "--duration", "0"]) == EXIT_USAGE
    assert "--duration" in capsys.readouterr().err


def test_scenarios_lists_the_builtins(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["scenarios"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == builtin_scenarios()


def test_run_writes_the_summary_with_the_issue_keys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.json"
    assert main(["run", "paper", "--duration", "0.1", "--seed", "3", "--summary", str(out)]) == 0
    summary = json.loads(out.read_text())
    assert summary.keys() >= SUMMARY_KEYS
    assert (summary["scenario"], summary["seed"], summary["control_steps"]) == ("paper", 3, 5)
    assert summary["duration_s"] == pytest.approx(0.1)
    assert summary["schema_version"] == SCHEMA_VERSION
    assert set(summary["planning"]["compute_ms"]) == {"p50", "p99", "max"}
    assert summary["planning"]["periods"] == 15  # 3 vehicles x 5 periods
    assert len(summary["vehicles"]) == 3
    assert "min clearance obstacle" in capsys.readouterr().out
