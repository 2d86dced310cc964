"""In-process closed-loop landing trials and their statistics (``helipad eval``).

Trial ``i`` of a run with seed ``S`` is ``sample_trial(scenario, S + i)``, so
any single trial can be rerun alone. A trial succeeds when the drone's centre
(not its camera) lands within ``POS_TOL_M`` of the pad centre and its heading
within ``YAW_TOL_DEG`` (modulo 180°, the H's symmetry).
Position and yaw statistics are over the trials that landed; the success
rate is over all trials.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from helipad.camera import BEBOP2
from helipad.pad import DEFAULT_PAD, PadSpec, get_profile
from helipad.servo_settings import LAW_DESCRIPTIONS, ServoSettings
from helipad.sim.closedloop import TrialResult, loop_params_from, oracle_factory, run_trial
from helipad.sim.scenarios import get_scenario, sample_trial
from helipad.stats import percentiles

POS_TOL_M = 0.10
YAW_TOL_DEG = 5.0
PERCEPTIONS = ("vision", "oracle")
LAWS = tuple(LAW_DESCRIPTIONS)


def run_one(
    scenario: str,
    seed: int,
    *,
    law: str = "ours",
    perception: str = "vision",
    pad: str | PadSpec = DEFAULT_PAD,
    pad_speed_mps: float | None = None,
    servo: ServoSettings | None = None,
    video_latency_ms: float | None = None,
) -> TrialResult:
    """Fly trial ``seed`` of ``scenario`` with the servo and landing settings ``servo``.

    ``servo`` defaults to ``ServoSettings(law=law)``; when given, ``law`` is not used.
    ``video_latency_ms`` delays every frame by that much from capture to the servo
    (``helipad.sim.video``; stamps stay capture times) in place of the scenario's mean
    latency (``bebop`` draws one per flight, the others have none).
    ``perception="vision"`` runs renderer -> detector -> tracker;
    ``"oracle"`` uses projected true corners (fast, for control-law tests only).
    """
    if perception not in PERCEPTIONS:
        raise ValueError(f"perception must be one of {PERCEPTIONS}, got {perception!r}")
    servo = ServoSettings(law=law) if servo is None else servo
    spec = get_profile(pad) if isinstance(pad, str) else pad
    setup = sample_trial(
        get_scenario(scenario, pad_speed_mps=pad_speed_mps),
        seed,
        spec,
        BEBOP2,
        asked_yaw_rad=float(np.radians(servo.landing_yaw_deg)),
    )
    if perception == "vision":
        from helipad.sim.vision import vision_factory  # the renderer/detector stack

        factory: Any = vision_factory
    else:
        factory = oracle_factory
    video = setup.video  # the scenario's (ideal but for ``bebop``)
    if video_latency_ms is not None:  # a fixed latency, the scenario's jitter and losses kept
        video = replace(video, latency_s=video_latency_ms / 1e3)
    return run_trial(setup, spec, factory, loop_params_from(servo, video=video), BEBOP2)


def summarise(results: list[TrialResult], scenario: str) -> dict[str, Any]:
    """The ``helipad eval --json`` figures for a list of trials."""
    landed = [r for r in results if r.landed]
    pos = [r.pos_err_m for r in landed]
    yaw = [r.yaw_err_deg for r in landed]
    t_land = [r.touchdown_s for r in landed if r.touchdown_s is not None]
    ok = sum(r.success(POS_TOL_M, YAW_TOL_DEG) for r in results)
    return {
        "scenario": scenario,
        "trials": len(results),
        "landed": len(landed),
        "success_rate": ok / len(results) if results else 0.0,
        "pos_err_m": {**percentiles(pos), "max": max(pos) if pos else None},
        "yaw_err_deg": {**percentiles(yaw), "max": max(yaw) if yaw else None},
        "time_to_land_s": percentiles(t_land),
    }


def run_trials(
    scenario: str,
    trials: int,
    seed: int = 0,
    *,
    law: str = "ours",
    perception: str = "vision",
    pad: str = DEFAULT_PAD,
    pad_speed_mps: float | None = None,
    servo: ServoSettings | None = None,
    video_latency_ms: float | None = None,
    progress: Callable[[int, TrialResult], None] | None = None,
) -> list[TrialResult]:
    """Trials ``seed .. seed + trials - 1`` in this process, in order."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    out = []
    for i in range(trials):
        r = run_one(
            scenario,
            seed + i,
            law=law,
            perception=perception,
            pad=pad,
            pad_speed_mps=pad_speed_mps,
            servo=servo,
            video_latency_ms=video_latency_ms,
        )
        out.append(r)
        if progress is not None:
            progress(i, r)
    return out
