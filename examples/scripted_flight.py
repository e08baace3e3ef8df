"""A scripted formation flight through the Gymnasium API, written to an MP4.

Three vehicles of the ``paper`` scenario fly in the environment's ``position`` mode (each
vehicle's MPC flies to a target given every step, obstacle and collision constraints in force):

1. take off from the floor into the paper's formation (its printed, in-line offsets) around a
   hover point;
2. midway, switch the formation to the triangle of ``paper-triangle``;
3. push vehicle 0 sideways with a gust (an external force for a short time);
4. land: descend until the legs touch the floor. The touchdown is a floor contact, which ends
   the episode (``terminated``); so that the MPC may reach the floor, the arena's lower bound is
   lowered to just below the landing height.

Targets blend smoothly (minimum jerk) between the phases; the phases scale with ``--duration``
(take-off in the first 30 %, shape switch 35-55 %, gust 55-65 %, descent 70-90 %).
The MPCs predict over ``--horizon`` periods (default 35, half the paper's 70, for a quick run).
Runs headless (``MUJOCO_GL=egl``, the default)::

    python examples/scripted_flight.py --output videos/scripted_flight.mp4 --duration 6
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

import gymnasium
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

import mjformation  # noqa: F401  (registers mjformation/Formation-v0, selects MUJOCO_GL)
from mjformation.config import Scenario, load_scenario
from mjformation.env import FormationEnv
from mjformation.formation import minimum_jerk
from mjformation.video import VideoRecorder
from mjformation.world import LANDING_HEIGHT

HOVER_POINT = np.array([-1.0, -1.0, 1.5])
"""Centre of the formation in flight (m, world frame), clear of the paper's box."""

GUST_FORCE = (0.0, 4.0, 0.0)
"""The gust on vehicle 0 (N, world frame)."""

EXAMPLE_HORIZON = 35
"""MPC prediction horizon of the example (periods, 0.7 s): half the paper's N = 70, which
makes each solve several times cheaper so that the default flight renders in about a minute."""

TOUCHDOWN_DEPTH = 0.02
"""How far below the landing height (m) the landing targets and the arena floor are set, so
that the MPC presses the legs onto the floor instead of hovering just above it."""


# Phase boundaries as fractions of the flight's duration.
TAKEOFF_END = 0.3
SWITCH_START, SWITCH_END = 0.35, 0.55
GUST_START, GUST_LENGTH = 0.55, 0.1
LANDING_START, LANDING_END = 0.7, 0.9


def _blend(
    start: NDArray[np.float64], end: NDArray[np.float64], t: float, t0: float, t1: float
) -> NDArray[np.float64]:
    """Minimum-jerk blend from ``start`` (t <= t0) to ``end`` (t >= t1)."""
    phase = minimum_jerk(np.array([(t - t0) / (t1 - t0)]))[0]
    return start + phase * (end - start)


def targets(
    t: float,
    duration: float,
    initial: NDArray[np.float64],
    line: NDArray[np.float64],
    triangle: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(n, 3) CoM targets at time ``t`` of a ``duration`` s flight: take-off, shape switch,
    hover, landing (m, world frame)."""
    offsets = _blend(line, triangle, t, SWITCH_START * duration, SWITCH_END * duration)
    airborne = HOVER_POINT + offsets
    if t < LANDING_START * duration:
        return _blend(initial, airborne, t, 0.0, TAKEOFF_END * duration)
    ground = airborne.copy()
    ground[:, 2] = LANDING_HEIGHT - TOUCHDOWN_DEPTH
    return _blend(airborne, ground, t, LANDING_START * duration, LANDING_END * duration)


def flight_scenario(duration: float, horizon: int) -> Scenario:
    """``paper`` for ``duration`` seconds with an MPC prediction horizon of ``horizon``
    periods, its arena floor just below the landing height."""
    paper = load_scenario("paper")
    r_min = (*paper.mpc.r_min[:2], LANDING_HEIGHT - TOUCHDOWN_DEPTH)
    mpc = dataclasses.replace(paper.mpc, r_min=r_min, N=horizon)
    return paper.replace(duration=duration, settle_s=0.0, mpc=mpc)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--output", type=Path, default=Path("videos/scripted_flight.mp4"), help="MP4 path"
    )
    parser.add_argument("--duration", type=float, default=6.0, help="flight time (s)")
    parser.add_argument("--fps", type=float, default=30.0, help="video frame rate")
    parser.add_argument("--width", type=int, default=640, help="frame width (pixels, even)")
    parser.add_argument("--height", type=int, default=480, help="frame height (pixels, even)")
    parser.add_argument("--camera", default="follow", help='scene camera ("wide", "follow")')
    parser.add_argument("--seed", type=int, default=0, help="reset seed")
    parser.add_argument(
        "--horizon",
        type=int,
        default=EXAMPLE_HORIZON,
        help=f"MPC prediction horizon N in periods (default {EXAMPLE_HORIZON}; the paper's: 70)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Fly the script, write the MP4, print what happened; returns the exit status."""
    args = _parser().parse_args(argv)
    if args.duration < 1.0:
        print(f"error: --duration {args.duration}: fly at least 1 s", file=sys.stderr)
        return 2
    scenario = flight_scenario(args.duration, args.horizon)
    env = gymnasium.make("mjformation/Formation-v0", scenario=scenario, control_mode="position")
    flight = env.unwrapped
    assert isinstance(flight, FormationEnv)
    sim = flight.sim
    initial = scenario.initial_positions()
    line = np.array(scenario.vehicles.offsets)
    triangle = np.array(load_scenario("paper-triangle").vehicles.offsets)

    recorder = VideoRecorder(
        sim.world,
        args.output,
        width=args.width,
        height=args.height,
        fps=args.fps,
        camera=args.camera,
        safety_margin=scenario.mpc.protection_radius,
    )
    env.reset(seed=args.seed)
    pushed = False
    terminated = truncated = False
    info: dict = {}
    min_clearance = np.inf
    progress = tqdm(
        total=flight.max_steps,
        disable=args.no_progress or not sys.stderr.isatty(),
        unit="step",
        leave=False,
    )
    with recorder, progress:
        while not (terminated or truncated):
            t = sim.time
            if not pushed and t >= GUST_START * args.duration:
                flight.push(0, GUST_FORCE, GUST_LENGTH * args.duration)
                pushed = True
            goal = targets(t + scenario.control_period, args.duration, initial, line, triangle)
            _, _, terminated, truncated, info = env.step(flight.position_action(goal))
            min_clearance = min(min_clearance, *info["clearance_vehicles"])
            recorder.capture(sim.time, sim.trails(), sim.predictions)
            progress.update(1)
        recorder.finish()
    env.close()

    touchdowns = [e for e in sim.contact_events if e.other == "floor"]
    others = [e for e in sim.contact_events if e.other != "floor"]
    print(f"flew {sim.time:.2f} s of {args.duration:.2f} s, {recorder.frame_count} frames")
    print(f"touchdowns: {[(e.vehicle, round(e.time, 2)) for e in touchdowns]}")
    print(f"other contacts: {len(others)}, min vehicle clearance {min_clearance:.3f} m")
    print(f"video: {args.output}")
    return 0 if not others else 1


if __name__ == "__main__":
    raise SystemExit(main())
