"""Safety campaign: generator validity and reproducibility, identical records across backends
and worker counts, replay of saved failures, resume after an interruption, report numbers."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mjformation import cli
from mjformation.campaign import (
    CampaignError,
    RangesError,
    generate,
    load_ranges,
    replay,
    run_campaign,
    runner,
    stats,
)
from mjformation.campaign.ranges import REFERENCE_KINDS
from mjformation.campaign.records import exit_status, identity, make_record, read_journal
from mjformation.campaign.runner import failure_path
from mjformation.campaign.stats import clopper_pearson_interval, clopper_pearson_upper
from mjformation.campaign.toml_text import dumps
from mjformation.mpc import CommitOutcome
from mjformation.mpc.config import rest_separation

EPISODES = 20
TINY = {
    "duration": 0.6,
    "settle_s": 0.2,
    "base_overrides": {"mpc": {"N": 27, "M": 2}},  # the braking plan needs N - M >= 25
    "vehicles": {"count": [2, 3]},
    "reference": {"hold_end": 0.2, "switch_start": [0.1, 0.2], "switch_duration": [0.2, 0.3]},
}
"""Episodes of 30 control periods, the shortest horizon the braking plan allows."""


def tiny() -> Any:
    return load_ranges(overrides=TINY)


def identities(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [identity(r) for r in sorted(records, key=lambda r: r["episode"])]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The 20-episode tiny campaign in this process (workers = 1)."""
    out = tmp_path_factory.mktemp("campaign") / "w1"
    return run_campaign(out, EPISODES, seed=7, ranges=tiny(), workers=1, progress=False)


# --------------------------------------------------------------------------- generator


def test_every_generated_scenario_loads_and_matches_its_labels() -> None:
    ranges = load_ranges()
    kinds, moving, ground = set(), 0, 0
    for k in range(300):
        episode = generate(3, k, ranges)
        scenario = episode.scenario()  # raises GeneratorError if validation rejects it
        labels = episode.labels
        assert scenario.n_vehicles == labels["n_vehicles"]
        assert 2 <= labels["n_vehicles"] <= 8
        assert len(scenario.obstacles) == labels["n_boxes"] <= 5
        assert scenario.comms.loss_probability == labels["loss_probability"] <= 0.5
        assert scenario.comms.delay_periods == labels["delay_periods"] <= 3
        assert scenario.duration == ranges.duration
        assert scenario.mpc.N == 70
        assert_starts_off_moving_paths(scenario)
        assert_targets_keep_the_rest_separation(scenario)
        assert_rest_points_clear_static_boxes(scenario)
        kinds.add(labels["reference_kind"])
        moving += labels["n_moving_boxes"]
        ground += labels["ground_start"]
    assert kinds == set(REFERENCE_KINDS)
    assert moving > 0 and ground > 0


def assert_targets_keep_the_rest_separation(scenario: Any) -> None:
    """Starts and final targets at least the rest separation apart on some axis: closer ones
    cannot all be held by committed plans (docs/campaign.md)."""
    c = scenario.mpc
    rest = rest_separation(c.safety_distance, c.tube_radius, c.max_speed, c.Ts)
    formation = scenario.formation()
    starts = np.asarray(scenario.initial_positions(), dtype=float)
    final = np.array(
        [formation.target(i, [scenario.duration])[0] for i in range(scenario.n_vehicles)]
    )
    for points in (starts, final):
        gaps = np.abs(points[:, None] - points[None]).max(axis=2)
        assert gaps[np.triu_indices(len(points), 1)].min() >= rest, (points, rest)


def assert_rest_points_clear_static_boxes(scenario: Any) -> None:
    """Starts and final targets outside every static box inflated by what the commit MIQP
    keeps a resting plan from it (protection radius, own promise, corner-cutting margin at
    max_speed, tightening): nearer ones cannot be rest points (e.g. a vehicle that starts
    0.44 m from a box never commits, the campaign of seed 0, episode 29)."""
    c = scenario.mpc
    grow = (
        c.protection_radius
        + c.tube_radius
        + c.max_speed * c.constraint_stride * c.Ts / 2.0
        + c.obstacle_tightening
    )
    formation = scenario.formation()
    starts = np.asarray(scenario.initial_positions(), dtype=float)
    final = np.array(
        [formation.target(i, [scenario.duration])[0] for i in range(scenario.n_vehicles)]
    )
    for box in scenario.obstacles:
        if np.any(box.velocity):
            continue
        for points in (starts, final):
            inside = np.all((points > box.lower - grow) & (points < box.upper + grow), axis=1)
            assert not inside.any(), (box.name, grow, points[inside])


def assert_starts_off_moving_paths(scenario: Any) -> None:
    """The premise of docs/safety.md for moving boxes: no start within the protection radius
    of anywhere a moving box goes inside the arena, checked on a dense time grid."""
    config = scenario.mpc
    starts = np.asarray(scenario.initial_positions(), dtype=float)
    for box in scenario.obstacles:
        if not np.any(box.velocity):
            continue
        for t in np.arange(0.0, 60.0, 0.05):
            lower, upper = box.at(t)
            if np.any(lower > np.asarray(config.r_max)) or np.any(upper < np.asarray(config.r_min)):
                break
            r = config.protection_radius
            inside = np.all((starts > lower - r) & (starts < upper + r), axis=1)
            assert not inside.any(), (box.name, t, starts[inside])


def test_generator_is_a_function_of_seed_and_index() -> None:
    ranges = load_ranges()
    a, b = generate(11, 42, ranges), generate(11, 42, ranges)
    assert a.text == b.text and a.digest == b.digest
    assert generate(11, 43, ranges).text != a.text
    assert generate(12, 42, ranges).text != a.text


def test_switching_a_part_on_keeps_the_other_draws() -> None:
    off = generate(5, 9, load_ranges(overrides={"sensors": {"enabled": False}}))
    on = generate(5, 9, load_ranges())
    data_off, data_on = tomllib.loads(off.text), tomllib.loads(on.text)
    assert "sensors" in data_on and "sensors" not in data_off
    del data_on["sensors"]
    assert data_on == data_off


def test_stress_ranges_change_only_the_comms() -> None:
    """benchmarks/campaign_stress.toml draws 2-3 periods of delay and 20-50 % loss on the
    default campaign's scenarios (the comms have their own stream)."""
    stress = load_ranges(Path(__file__).parents[1] / "benchmarks" / "campaign_stress.toml")
    for index in range(6):
        plain = tomllib.loads(generate(0, index, load_ranges()).text)
        hard = tomllib.loads(generate(0, index, stress).text)
        assert 2 <= hard["comms"]["delay_periods"] <= 3
        assert 0.2 <= hard["comms"]["loss_probability"] <= 0.5
        del plain["comms"], hard["comms"]
        assert hard == plain


def test_toml_writer_round_trips_doubles_exactly() -> None:
    rng = np.random.default_rng(0)
    values = [float(v) for v in rng.normal(0.0, 1e3, 200)] + [1e-300, -0.0, 5e-324, 2.0**60]
    data = {"x": values, "t": {"y": [[1, 2.5], [3, -4.25]], "s": 'a "q"'}, "a": [{"k": 1.0}]}
    back = tomllib.loads(dumps(data, header="line one\nline two"))
    assert back == data
    assert all(
        math.copysign(1, u) == math.copysign(1, v) for u, v in zip(back["x"], values, strict=True)
    )


def test_ranges_errors_name_the_key(tmp_path: Path) -> None:
    with pytest.raises(RangesError, match=r"vehicles\.cont: unknown key \(did you mean 'count'"):
        load_ranges(overrides={"vehicles": {"cont": [2, 3]}})
    with pytest.raises(RangesError, match=r"comms\.loss: got \[0\.5, 0\.1\]"):
        load_ranges(overrides={"comms": {"loss": [0.5, 0.1]}})
    with pytest.raises(RangesError, match=r"obstacles\.p_moving: out of range"):
        load_ranges(overrides={"obstacles": {"p_moving": 1.5}})
    with pytest.raises(RangesError, match=r"disturbances\.push_force: .*<= 320 N"):
        load_ranges(overrides={"disturbances": {"push_force": [1.0, 1e4]}})
    bad = tmp_path / "r.toml"
    bad.write_text("duration = [", encoding="utf-8")
    with pytest.raises(RangesError, match="not valid TOML"):
        load_ranges(bad)


# --------------------------------------------------------------------------- records


def test_collisions_count_vehicles_and_boxes_not_the_floor() -> None:
    events = [{"other": "floor"}, {"other": "quad1"}, {"other": "box0"}, {"other": "quad0"}]
    summary = {"contacts": 4, "contact_events": events, "max_tilt_deg": 31.0}
    rec = make_record({"episode": 0}, summary, 30.0, 0.01, None)
    assert (rec["collisions"], rec["contacts_vehicle"], rec["contacts_obstacle"]) == (3, 2, 1)
    assert rec["contacts_floor"] == 1
    assert rec["failure_reasons"] == "collision;floor"
    assert rec["reached_all"] is True and rec["reached_source"] == "final_error"
    tilted = make_record({"episode": 0}, {"max_tilt_deg": 32.5}, 30.0, 0.5, None)
    assert tilted["failure_reasons"] == "not_reached;tilt"
    broken = {"rules": {"separation_margin_min_m": -0.01}, "status": "diverged"}
    rec = make_record({"episode": 0}, broken, 30.0, 0.0, None)
    assert rec["failure_reasons"] == "rule;status:diverged"
    unsafe = make_record(
        {"episode": 0}, {"status": "unsafe", "deadline_misses": 3}, 30.0, 0.0, None
    )
    assert not unsafe["failed"]  # deadline misses alone depend on the machine: no failure


def test_clopper_pearson_bounds() -> None:
    assert clopper_pearson_upper(0, 1000) == pytest.approx(1.0 - 0.05 ** (1 / 1000), rel=1e-9)
    assert clopper_pearson_upper(0, 1000) == pytest.approx(0.002991, abs=1e-6)
    lo, hi = clopper_pearson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.187086, 0.812914), abs=1e-6)
    assert clopper_pearson_interval(10, 10)[1] == 1.0


# --------------------------------------------------------------------------- execution


def test_records_identical_with_two_workers(reference: Any, tmp_path: Path) -> None:
    two = run_campaign(
        tmp_path / "w2", EPISODES, seed=7, ranges=tiny(), workers=2, progress=False, report=False
    )
    assert [r["episode"] for r in two.records] == list(range(EPISODES))
    assert identities(two.records) == identities(reference.records)
    assert all(r["wall_time_s"] > 0 for r in two.records)


def test_records_identical_on_ray(reference: Any, tmp_path: Path) -> None:
    pytest.importorskip("ray")
    on_ray = run_campaign(
        tmp_path / "ray",
        EPISODES,
        seed=7,
        ranges=tiny(),
        workers=2,
        backend="ray",
        progress=False,
        report=False,
    )
    assert identities(on_ray.records) == identities(reference.records)


def test_saved_failure_reproduces_its_record(reference: Any, tmp_path: Path) -> None:
    failed = [r for r in reference.records if r["failed"]]
    assert failed, "the tiny campaign should have failures (0.6 s is too short to arrive)"
    saved = [p.name for p in (reference.out / "failures").glob("*.toml")]
    assert sorted(saved) == sorted(failure_path(reference.out, r["episode"]).name for r in failed)
    rec = failed[0]
    path = failure_path(reference.out, rec["episode"])
    assert identity(replay(path)) == identity(rec)
    summary = tmp_path / "summary.json"
    code = cli.main(["run", str(path), "--summary", str(summary), "--no-progress"])
    assert code == exit_status([rec]) != 0  # the run's verdict is the campaign's
    s = json.loads(summary.read_text())
    for key in ("min_clearance_obstacle_m", "min_clearance_vehicles_m", "max_tilt_deg"):
        assert s[key] == rec[key], key  # bit-identical floats
    assert s["contacts"] == rec["contacts"] and s["seed"] == rec["scenario_seed"]


def test_resume_after_interrupt_neither_redoes_nor_loses(reference: Any, tmp_path: Path) -> None:
    out = tmp_path / "resumed"
    seen: list[int] = []

    def stop_after_seven(rec: dict[str, Any]) -> None:
        seen.append(rec["episode"])
        if len(seen) == 7:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(
            out, EPISODES, 7, tiny(), workers=2, progress=False, on_record=stop_after_seven
        )
    assert sorted(read_journal(out / "records.jsonl")) == sorted(seen)
    with (out / "records.jsonl").open("a") as f:
        f.write('{"episode": 19, "cut by a cra')  # a kill in the middle of a write
    with pytest.raises(CampaignError, match="pass --resume"):
        run_campaign(out, EPISODES, 7, tiny(), progress=False)
    with pytest.raises(CampaignError, match="same --seed and --ranges"):
        run_campaign(out, EPISODES, 8, tiny(), resume=True, progress=False)
    again: list[int] = []
    result = run_campaign(
        out,
        EPISODES,
        7,
        tiny(),
        workers=1,
        resume=True,
        progress=False,
        report=False,
        on_record=lambda r: again.append(r["episode"]),
    )
    assert sorted(again) == sorted(set(range(EPISODES)) - set(seen))
    lines = (out / "records.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["episode"] for line in lines) == list(range(EPISODES))
    assert identities(result.records) == identities(reference.records)


def test_report_numbers_and_render_commands(reference: Any) -> None:
    text = (reference.out / "report.md").read_text()
    n = len(reference.records)
    k = sum(1 for r in reference.records if r["collisions"] > 0)
    assert f"| collisions (vehicle-vehicle or vehicle-box contact) | {k} of {n} =" in text
    assert f"{100 * clopper_pearson_upper(k, n):.2f} %" in text
    for name in ("clearance", "tilt_solve", "by_vehicles"):
        assert (reference.out / "figures" / f"{name}.png").stat().st_size > 1000
    commands = [line for line in text.splitlines() if "--video" in line]
    assert len(commands) == min(10, n)
    for line in commands:
        path = Path(line.split("`mjformation run ")[1].split(" --video")[0])
        assert path.exists()


@pytest.mark.slow
def test_ctrl_c_through_the_cli_then_resume(tmp_path: Path) -> None:
    ranges = tmp_path / "tiny.toml"
    ranges.write_text(dumps(TINY), encoding="utf-8")
    out = tmp_path / "c"
    args = ["campaign", "--episodes", str(EPISODES), "--seed", "7", "--workers", "2"]
    args += ["--ranges", str(ranges), "--out", str(out), "--no-progress"]
    child = subprocess.Popen(
        [sys.executable, "-m", "mjformation.cli", *args],
        start_new_session=True,  # its own process group, as a terminal's Ctrl-C reaches it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    journal = out / "records.jsonl"
    deadline = time.monotonic() + 120
    while not (journal.exists() and len(journal.read_text().splitlines()) >= 3):
        assert time.monotonic() < deadline and child.poll() is None
        time.sleep(0.2)
    os.killpg(child.pid, signal.SIGINT)
    assert child.wait(60) == 130
    first = read_journal(journal)
    assert 3 <= len(first) < EPISODES
    status = cli.main([*args, "--resume"])
    lines = journal.read_text().splitlines()
    assert status == exit_status([json.loads(line) for line in lines])
    assert sorted(json.loads(line)["episode"] for line in lines) == list(range(EPISODES))


def test_parquet_holds_the_journal_sorted(reference: Any) -> None:
    pq = pytest.importorskip("pyarrow.parquet")
    rows = pq.read_table(reference.out / "episodes.parquet").to_pylist()
    assert [r["episode"] for r in rows] == list(range(EPISODES))
    journal = read_journal(reference.out / "records.jsonl")
    assert rows == [journal[i] for i in range(EPISODES)]


def test_cli_report_only_and_bad_options(
    reference: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    report = reference.out / "report.md"
    before = report.read_text()
    report.unlink()
    assert cli.main(["campaign", "--out", str(reference.out), "--report-only"]) == 0
    assert report.read_text() == before
    assert cli.main(["campaign", "--episodes", "0", "--out", str(tmp_path / "x")]) == 2
    assert "error: --episodes 0: must be >= 1" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicles]\ncount = [3, 2]\n", encoding="utf-8")
    assert cli.main(["campaign", "--ranges", str(bad), "--out", str(tmp_path / "y")]) == 2
    assert "vehicles.count: got [3, 2]" in capsys.readouterr().err


def test_cli_bad_output_folders_are_usage_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A file as --out, a folder without a campaign for --report-only, a corrupt manifest or
    journal: exit 2 with one error line naming the file and the fix (was a traceback, 1)."""
    a_file = tmp_path / "file"
    a_file.write_text("x", encoding="utf-8")
    assert cli.main(["campaign", "--episodes", "1", "--out", str(a_file)]) == 2
    err = capsys.readouterr().err
    assert f"error: --out {a_file}: cannot create the output folder" in err
    assert "Traceback" not in err
    empty = tmp_path / "empty"
    assert cli.main(["campaign", "--out", str(empty), "--report-only"]) == 2
    assert "campaign.json: cannot read the campaign manifest" in capsys.readouterr().err
    for name, text in (("notjson", "{bad"), ("nokeys", "{}")):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "campaign.json").write_text(text, encoding="utf-8")
        assert cli.main(["campaign", "--episodes", "1", "--out", str(folder), "--resume"]) == 2
        assert f"error: {folder / 'campaign.json'}: " in capsys.readouterr().err
    journal = tmp_path / "records.jsonl"
    journal.write_text('{"episode": 0}\ngarbage\n', encoding="utf-8")
    with pytest.raises(ValueError, match=r"records.jsonl: line 2 is not an episode record"):
        read_journal(journal)


@pytest.mark.parametrize(
    ("reasons", "status"),
    [
        (["", ""], 0),
        (["", "not_reached"], 7),
        (["not_reached", "error"], 4),
        (["status:diverged", ""], 4),
        (["not_reached;tilt", "error"], 3),
        (["collision;rule;not_reached", ""], 3),
        (["left_arena"], 3),
    ],
)
def test_exit_status_says_the_worst_failure(reasons: list[str], status: int) -> None:
    assert exit_status([{"failure_reasons": r} for r in reasons]) == status


def test_a_campaign_logged_to_a_file_prints_status_lines(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """With stderr not a terminal (pytest captures it) the bar is off and plain lines report
    episodes done, rate, ETA, failures and collisions; here one per episode (interval 0)."""
    monkeypatch.setattr(runner, "STATUS_INTERVAL_S", 0.0)
    result = run_campaign(tmp_path / "c", 3, seed=7, ranges=tiny(), workers=1, report=False)
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("campaign:")]
    assert [line.split(" episodes")[0] for line in lines] == [f"campaign: {k}/3" for k in (1, 2, 3)]
    failures = sum(r["failed"] for r in result.records)
    assert lines[-1].endswith(f"failures {failures}, collisions 0")


def test_records_count_commit_slots_and_stale_ones(reference: Any) -> None:
    """Every ``S = max(1, delay) + (loss > 0)``-th period opens one vehicle's commit window of
    ``W = 1 + (loss > 0)`` periods (the round-robin schedule, one period of margin on a lossy
    bus), so an episode of K periods has ceil(K / S) windows: each is one chance to commit, or
    up to W when the first does not commit, and has at most one commit. The stale chances are
    among them, and the outcome names are the controller's."""
    assert (CommitOutcome.NOT_SLOT.value, CommitOutcome.STALE.value) == ("not-slot", "stale")
    for r in reference.records:
        periods = round(r["duration_s"] / 0.02)
        lossy = r["loss_probability"] > 0
        windows = math.ceil(periods / (max(1, r["delay_periods"]) + lossy))
        assert windows <= r["commit_slots"] <= (1 + lossy) * windows, r
        assert r["commits"] <= windows, r
        assert 0 <= r["commit_stale"] <= r["commit_slots"]
    assert any(r["commit_stale"] > 0 for r in reference.records)


def test_noise_and_fault_bins_label_the_ranges_edges() -> None:
    bins = [stats.noise_bin({"position_noise_m": x}) for x in (0.0, 1e-4, 0.005, 0.0051, 0.02)]
    assert bins == ["none", "00-05 mm", "00-05 mm", "05-10 mm", "15-20 mm"]
    scales = [stats.fault_bin({"rotor_fault_scale": x}) for x in (0.7, 0.79, 0.8, 0.9999, 1.0)]
    assert scales == ["70-80 %", "70-80 %", "80-90 %", "90-100 %", "none"]


def test_worst_episodes_rank_unsafe_before_unreached() -> None:
    def rec(ep: int, collisions: int, status: str, failed: bool, clear: float) -> dict[str, Any]:
        return {
            "episode": ep,
            "collisions": collisions,
            "status": status,
            "failed": failed,
            "min_clearance_obstacle_m": None,
            "min_clearance_vehicles_m": clear,
        }

    records = [
        rec(0, 0, "completed", False, 0.10),  # fine, however close
        rec(1, 0, "completed", True, 0.15),  # not reached
        rec(2, 0, "unsafe", True, 0.50),  # a floor strike, far from everything
        rec(3, 1, "unsafe", True, 0.60),  # a collision
        rec(4, 0, "completed", True, 0.12),  # not reached, closer
    ]
    assert [r["episode"] for r in stats.worst(records, count=5)] == [3, 2, 4, 1, 0]
