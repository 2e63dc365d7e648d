"""Episode videos: an MP4 of side camera, B-mode and force that decodes, and the Fig. 5 trace beside it."""

import numpy as np

from scenarios.policies.examples import PressAlongProbeZ
from scenarios.runner.episode import EpisodeSpec, run_episode
from scenarios.runner.video import PANEL_W, VideoRecorder


def test_the_video_has_one_frame_per_step_and_does_not_change_the_episode(tmp_path):
    episode = EpisodeSpec(task=2, subject=101, seed=4, max_duration_s=1.0)
    plain = run_episode(PressAlongProbeZ(), episode)
    recorder = VideoRecorder(tmp_path / "ep.mp4", camera_size=(120, 160))
    filmed = run_episode(PressAlongProbeZ(), episode, subscribers=[recorder])
    steps = filmed.metrics["timesteps_run"] + 1
    assert recorder.frames == steps
    for key in plain.series:  # rendering the side camera for the video changes nothing the policy sees
        assert np.array_equal(plain.series[key], filmed.series[key], equal_nan=True), key
    import av

    with av.open(str(tmp_path / "ep.mp4")) as container:
        frames = list(container.decode(video=0))
    assert len(frames) == steps and (frames[0].height, frames[0].width) == (120, 160 + 2 * PANEL_W)
    trace = np.load(tmp_path / "ep.npz")
    assert trace["path_m"].shape == (steps, 3) and trace["stage"].shape == (steps,)
    assert trace["last_bmode"].ndim == 2 and trace["snapshots"].shape[0] == trace["snapshot_steps"].shape[0] == 0


def test_the_chosen_episodes_start_with_the_example_then_disagreements_with_the_tasks_in_turn():
    from scenarios.sweep.videos import choose_episodes

    def rec(arm, eid, task, ok):
        return {"key": f"{arm}/{eid}", "episode_id": eid, "plan": {"task": task}, "success": ok}

    records = []
    for t in (1, 2, 3):
        for i in range(3):
            eid = f"t{t}-normal-00{i}"
            records.append(rec("a", eid, t, True))
            records.append(rec("b", eid, t, not (i == 2 and t != 2)))  # b fails trial 2 of tasks 1 and 3
    records.append(rec("a", "t1-slim-000", 1, True))  # only one arm has it: never chosen
    chosen = choose_episodes(records, ["a", "b"], "t2-normal-001", 6)
    assert chosen == ["t2-normal-001", "t1-normal-002", "t3-normal-002", "t1-normal-000", "t2-normal-000",
                      "t3-normal-000"]
    assert choose_episodes(records, ["a", "b"], "missing", 2) == ["t1-normal-002", "t3-normal-002"]
    assert choose_episodes(records, ["a", "b"], None, 0) == []
