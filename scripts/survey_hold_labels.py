"""Where the Markov labeller holds, what does the survey label say? The same learner states labelled by both (issue 32).

Two DAgger-style roots of the same learner episodes, one labelled by the Markov labeller and one by ``expert-survey``
(docs/results/survey-labeller/label-fit/: the learner's states are bit-identical across the two), frame by frame: on
the skin, the Markov label holds (lateral < 0.05 mm and every rotation < 0.02° a step) exactly while the view is
acceptable (its hold rule), so those frames are the acceptable views the learner reached; this counts how many of
them the survey labels as a slide or turn instead, per episode.

    python scripts/survey_hold_labels.py data/lf-markov-train data/lf-survey-train
"""

from __future__ import annotations

import argparse
import glob
import json

import numpy as np

HOLD_MM, HOLD_DEG, SLIDE_MM, TURN_DEG = 0.05, 0.02, 0.2, 0.1


def moves(actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame: the lateral increment [mm] and the largest rotation increment [deg] of a (N, 6) action array."""
    return 1e3 * np.hypot(actions[:, 0], actions[:, 1]), np.degrees(np.abs(actions[:, 3:]).max(axis=1))


def hold_disagreement(markov: np.ndarray, survey: np.ndarray, stage: np.ndarray, episode: np.ndarray) -> dict:
    """Counts, overall and per episode: frames on the skin where the Markov label holds, and of those the ones where
    the survey label slides (> 0.2 mm) or turns (> 0.1°)."""
    if markov.shape != survey.shape or len(stage) != len(markov) or len(episode) != len(markov):
        raise ValueError("the two roots must hold the same frames")
    lat_m, rot_m = moves(markov)
    lat_s, rot_s = moves(survey)
    hold = (stage == 1) & (lat_m < HOLD_MM) & (rot_m < HOLD_DEG)
    slide = hold & ((lat_s > SLIDE_MM) | (rot_s > TURN_DEG))
    per = {int(e): {"frames": int((episode == e).sum()), "markov_holds": int((hold & (episode == e)).sum()),
                    "survey_slides_there": int((slide & (episode == e)).sum())} for e in np.unique(episode)}
    return {"contact_frames": int((stage == 1).sum()), "markov_holds": int(hold.sum()),
            "survey_slides_there": int(slide.sum()), "episodes": per}


def _load(root: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    import pandas as pd

    files = sorted(glob.glob(f"{root}/data/chunk-*/file-*.parquet"))
    frames = pd.concat([pd.read_parquet(f, columns=["episode_index", "frame_index", "action", "stage"])
                        for f in files], ignore_index=True)
    stage = np.array([np.ravel(x)[0] for x in frames["stage"].values])
    return (np.stack(frames["action"].values), stage, frames["episode_index"].values, frames["frame_index"].values)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("markov", help="the root labelled by the Markov labeller")
    parser.add_argument("survey", help="the same learner episodes labelled by expert-survey")
    args = parser.parse_args(argv)
    a_m, stage, ep_m, fr_m = _load(args.markov)
    a_s, _, ep_s, fr_s = _load(args.survey)
    if not (np.array_equal(ep_m, ep_s) and np.array_equal(fr_m, fr_s)):
        raise SystemExit("survey_hold_labels: the two roots do not hold the same episodes and frames")
    print(json.dumps(hold_disagreement(a_m, a_s, stage, ep_m)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
