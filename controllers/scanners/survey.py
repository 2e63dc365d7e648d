"""The acoustic-window survey of the classical scanners' task-5 search: which way into the kidney shows the hilum.

The left kidney's transverse plane through the hilum is reached from the flank through one of several acoustic
windows: approaches at different angles about the kidney's long axis, between ribs, the colon's gas and the bed,
all imaging the same plane (``twin.views.planes``, task 5's candidates). The atlas plane is the best window of
the population-mean subject; on a given subject a rib can shadow it, and the windows in between are shadowed too.
Measured still (end-expiration, 5 N) on validation subjects 10-19 in every body type: on 8 of the 30 no elevation
of the atlas window within ±35 mm passed the criterion (at best 0.47-0.73 of the section visible); on 7 of those
8 the window 40° round the kidney had an acceptable elevation, while those at 8-32° showed 0.18-0.66, so a local
search from the atlas never gets there. A sonographer who sees the hilum shadowed rolls the probe round the flank
to the next window and sweeps again: the survey does the same. The scanner sweeps the atlas window in elevation
as for every task; where its best elevation shows ``GOOD_WINDOW`` of the section it goes on as before (the same
episode as without the survey), else it orbits the probe about the atlas kidney's axis (at the hilum's level) by
each of ``WINDOW_TURNS_RAD`` in turn (those a robot can hold clear of the bed), sweeps each over
±``SURVEY_SWEEP_M`` (the hilum lay up to 29 mm off the atlas plane), and goes on from the best window
(``MIN_GAIN`` better than an earlier one to be taken; the learned-perception scanner takes the best-scored,
``LEARNED_WINDOW_GAIN``). In whichever window, the compass search then keeps the
plane's tilt within ``SURVEY_LIMITS`` of the atlas's.
"""

from __future__ import annotations

import math

import numpy as np

SURVEY_TASKS = (5,)
WINDOW_TURNS_RAD = (math.radians(40.0), math.radians(-40.0))  # the windows tried after the atlas's
SURVEY_SWEEP_M = 0.03  # each window's elevation sweep: ±3 cm (the hilum lay up to 29 mm off the atlas plane)
GOOD_WINDOW = 0.75  # a window whose best elevation shows this share of the section (a bin's mean over the
# breath) ends the survey: shadowed atlas windows showed at most 0.47-0.73 at any elevation, still (validation)
# the learned score's (search.py, perception=learned) level for the same: its share divides the segmented kidney by the
# atlas subject's section, and the subject's own section was 1.1-1.5 times that on most validation subjects (still
# views of 70 validation pairs, scripts/task5_shadow_design.py at 703938f), so a part-shadowed window reads 0.75-1.00
# of the section and ended the survey (every test-set failure swept that one window). At 0.8 the window the search
# starts in has an acceptable best view on 61 of the 70 pairs against 59 at 0.75 (15 and 167 obese gained, none lost,
# 5 more surveys); in closed loop (the stratified layout's first 40 task-5 episodes, both learned scanners) every
# episode ends as at 0.75, at the same step (docs/results/validation-task5-learned-v3/); ?good_window=0.75 gives the
# former learned default
LEARNED_GOOD_WINDOW = 0.8
# the learned survey's share (search.py, perception=learned, share=): "atlas" divides the segmented kidney by the atlas
# subject's expected section in pixels (segmenter.ImageQuality.share); "own" scores the survey's windows and bins by
# the segmented section's area over the subject's own section's, estimated from the atlas's area placed at the depth
# the subject's kidney is seen (controllers.perception.own_section), and ends it at GOOD_WINDOW like the oracle's share
# "own_stop": the survey ranks its windows and bins by the atlas share, as "atlas", and ends where the window it would
# choose shows GOOD_WINDOW of the subject's own section (the one-window stops on part-shadowed sections)
SHARES = ("atlas", "own", "own_stop")
DEFAULT_LEARNED_SHARE = "atlas"
TARGET_STEPS = 150  # a survey move not done in 10 s (15 Hz steps; a window the arm cannot reach) is given up
MIN_GAIN = 0.05  # another window replaces an earlier one only when this much better (the oracle's share)
# the learned score's (search.py, perception=learned) margin: the best-scored window is taken. Its window differences
# on the stratified validation layout's failures were 0.023 and 0.034 (docs/results/task5-learned-diagnosis/), under
# MIN_GAIN, which kept the atlas window where nothing was acceptable. A margin of 0 solved 3 more of the layout's first
# 40 task-5 episodes for hybrid and 1 more for admittance, and on the next 40 (fresh) the same outcomes; none lost
LEARNED_WINDOW_GAIN = 0.0
# the learned scanner that locates the hilum (search.py, hilum=located|plane) sweeps the chosen window once more over
# this half-range when no sweep of the survey showed it: hilum pixels appear only with the plane within ~5 mm of the
# hilum, and on validation subject 15 (obese; its hilum 23 mm off the atlas plane) the atlas window's ±2 cm sweep came
# no nearer than 20 mm and the survey windows' ±3 cm no nearer than 9 mm (registration error and breath phase added)
WIDE_SWEEP_M = 0.045
# the compass search's bounds after the survey (sy, fan, yaw, sx, rock): the plane's tilt (fan, yaw) stays within 3°
# of the atlas's. A tilted cut shows more kidney, so the visible share rewards tilting on: searches ended 12-14° off
# the transverse plane (validation subjects 11 normal and 18 slim, held-out 178 obese); the atlas's own tilt was
# within 7.6° of every validation subject's (10-19, each body type), inside the criterion's 10°.
SURVEY_LIMITS = np.array([0.03, math.radians(3.0), math.radians(3.0), 0.04, math.radians(25.0)])


def orbit(T_torso_probe: np.ndarray, pivot: np.ndarray, turn_rad: float) -> np.ndarray:
    """The pose turned by ``turn_rad`` about its own imaging-plane normal (probe y) through ``pivot`` (torso
    frame): the imaging plane stays, the probe rolls round the flank to another window."""
    n = T_torso_probe[:3, 1]
    K = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
    R = np.eye(3) + math.sin(turn_rad) * K + (1.0 - math.cos(turn_rad)) * (K @ K)
    out = np.array(T_torso_probe, float)
    out[:3, :3] = R @ T_torso_probe[:3, :3]
    out[:3, 3] = pivot + R @ (T_torso_probe[:3, 3] - pivot)
    return out


def survey_windows(task_id: int, T_torso_atlas: np.ndarray) -> list[np.ndarray]:
    """The windows the survey tries after the atlas's own (T_torso_probe each, at contact onset on the atlas
    subject's skin): the atlas plane orbited by ``WINDOW_TURNS_RAD`` about the atlas kidney's axis at the hilum's
    level, those clear of the bed (``twin.views.planes.clear_of_bed``); none for tasks outside ``SURVEY_TASKS``."""
    if int(task_id) not in SURVEY_TASKS:
        return []
    from controllers.perception.segmenter import atlas_for
    from twin.views.planes import clear_of_bed, contact_onset

    _, subject = atlas_for(int(task_id), T_torso_atlas)
    marks = subject.anatomy.landmarks
    e, centre = marks["left_kidney_axis"], marks["left_kidney_centre"]
    pivot = centre + e * float(e @ (marks["left_hilum"] - centre))  # on the atlas beam, at the hilum's level
    out = []
    for turn in WINDOW_TURNS_RAD:
        T = orbit(np.asarray(T_torso_atlas, float), pivot, turn)
        T[:3, 3] = contact_onset(subject.shape, T[:3, :3], T[:3, 3])
        if clear_of_bed(T):
            out.append(T)
    return out


def better_window(score: float, best_score: float, min_gain: float = MIN_GAIN) -> bool:
    """Whether a window's best-bin quality replaces the best so far (``min_gain`` better: ``MIN_GAIN``, or the
    scanner's opt-in ``window_gain``)."""
    return score > best_score + min_gain


def default_window_gain(perception: str) -> float:
    """The survey's margin a scanner takes unless named (``window_gain=``): ``LEARNED_WINDOW_GAIN`` for
    ``perception="learned"``, else ``MIN_GAIN`` (the oracle scanners, as before)."""
    return LEARNED_WINDOW_GAIN if perception == "learned" else MIN_GAIN


def default_good_window(perception: str, share: str = "atlas") -> float:
    """The best-bin score that ends the survey unless named (``good_window=``): ``LEARNED_GOOD_WINDOW`` for
    ``perception="learned"`` with the atlas share, else ``GOOD_WINDOW`` (the oracle scanners, as before, and the
    learned ones with ``share="own"`` or ``"own_stop"``, whose share estimates the oracle's)."""
    return LEARNED_GOOD_WINDOW if perception == "learned" and share == "atlas" else GOOD_WINDOW


def default_share(perception: str) -> str:
    """The survey's share unless named (``share=``): ``DEFAULT_LEARNED_SHARE`` for ``perception="learned"``, ``atlas``
    for the oracle (whose share is the simulator's, of the subject's own section, whatever the name)."""
    return DEFAULT_LEARNED_SHARE if perception == "learned" else "atlas"


def check_share(share: str, perception: str) -> str:
    """``share`` if one of ``SHARES`` (all but ``atlas`` with ``perception="learned"`` only), else a ValueError naming
    them."""
    if share not in SHARES or (share != "atlas" and perception != "learned"):
        raise ValueError(f"share must be one of {', '.join(SHARES)} (own and own_stop with perception=learned only), "
                         f"got {share!r} with perception={perception!r}")
    return share


def check_good_window(good_window: float) -> float:
    """``good_window`` as float if a number in [0, 1], else a ValueError naming the range and the defaults."""
    if isinstance(good_window, bool) or not isinstance(good_window, (int, float)) \
            or not 0.0 <= float(good_window) <= 1.0:
        raise ValueError(f"good_window must be a number in [0, 1] (the default is survey.GOOD_WINDOW = {GOOD_WINDOW} "
                         f"for the oracle, {LEARNED_GOOD_WINDOW} for perception=learned), got {good_window!r}")
    return float(good_window)


def check_window_gain(window_gain: float) -> float:
    """``window_gain`` as float if a number in [0, 1] (how much better a later window must score to replace an
    earlier one), else a ValueError naming the range and the defaults (``default_window_gain``)."""
    if isinstance(window_gain, bool) or not isinstance(window_gain, (int, float)) \
            or not 0.0 <= float(window_gain) <= 1.0:
        raise ValueError(f"window_gain must be a number in [0, 1] (the default is survey.MIN_GAIN = {MIN_GAIN} "
                         f"for the oracle, {LEARNED_WINDOW_GAIN} for perception=learned), got {window_gain!r}")
    return float(window_gain)
