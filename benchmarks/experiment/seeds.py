"""The experiment's 30 episode seeds, written down so that anyone gets the same episodes.

A seed fixes the highway-env scene (the initial positions and speeds of the ego and the 40
other vehicles, the NPCs' IDM/MOBIL parameters), the offline planner's random draws and
MPPI's sampling key (:func:`mpcbuilder.driving.envs.episode.run_episode` passes one seed to all
three). The paper used "30 randomly generated initial positions"; its seeds are not
published, so these are ours.

They are ``100 .. 129``: disjoint from seeds ``0 .. 7``, on which the offline planner's
recklessness was calibrated (:mod:`planner.hurried`), so the calibration scenes are not
also the test scenes. They are listed literally rather than as ``range(100, 130)`` so a
reader of the report can match them to this file by eye, and so that editing one is a
visible change.
"""

from __future__ import annotations

#: The 30 seeds of the paper-sized experiment (Tables II, III and Fig. 7).
SEEDS: tuple[int, ...] = (
    100, 101, 102, 103, 104, 105, 106, 107, 108, 109,
    110, 111, 112, 113, 114, 115, 116, 117, 118, 119,
    120, 121, 122, 123, 124, 125, 126, 127, 128, 129,
)  # fmt: skip

#: ``--quick`` (CI): the first two seeds.
QUICK_SEEDS: tuple[int, ...] = SEEDS[:2]

#: ``--planner local``: the real-model subset, the first four of the 30 seeds on which the
#: ego does not start in lane 0 (101 and 105 start in lane 2, 103 and 106 in lane 1).
#: Why not all 30: a CPU-served 135M model takes 4-9 s per decision and the simulator
#: waits for it, so one seed (three methods, about 120 decisions) costs about 12 minutes
#: on a 2-core machine; four fit in an hour. Why not lane 0: the packaged SmolLM2 answers
#: LANE_LEFT almost always, and there every LANE_LEFT is refused ("no lane"): such
#: episodes test nothing.
LOCAL_LLM_SEEDS: tuple[int, ...] = (101, 103, 105, 106)

#: Recklessness values of the offline planner's sweep (probability of asking for a lane
#: change although the target-lane gap is too small). 0.12 and 1.0 are the planner's
#: defaults with and without the safety instruction (planner.hurried.DEFAULT_RECKLESSNESS),
#: so those points reuse the Table II and Table III episodes instead of running them twice.
RECKLESSNESS_SWEEP: tuple[float, ...] = (0.0, 0.12, 0.25, 0.5, 1.0)

#: ``--episodes N`` (runs at scale): seeds ``SCALE_SEED_START .. SCALE_SEED_START + N - 1``,
#: disjoint from the calibration seeds 0 .. 7 and the experiment's 100 .. 129.
SCALE_SEED_START = 1000
