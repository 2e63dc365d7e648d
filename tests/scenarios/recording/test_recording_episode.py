"""A live episode's recording, read back with rerun's own reader: the entities, one row per 15 Hz step, one F/T row
per 100 Hz sensor sample with the sensor's values, one chunk path per policy call; and recording changes nothing."""

import numpy as np
import pytest

pytest.importorskip("rerun")

from scenarios.policies.registry import default_controller, make_policy  # noqa: E402
from scenarios.recording import stream  # noqa: E402
from scenarios.recording.readback import summarize, timeline_values  # noqa: E402
from scenarios.recording.recorder import RerunRecorder  # noqa: E402
from scenarios.recording.scene import link_names, urdf_visuals  # noqa: E402
from scenarios.runner.episode import SETTLE_TICKS, EpisodeSpec, run_episode  # noqa: E402
from twin import spec  # noqa: E402
from twin.kinematics import URDF_PATH  # noqa: E402

EPISODE = EpisodeSpec(task=2, subject=3, seed=1, max_duration_s=1.0)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "episode.rrd"
    policy = make_policy("hybrid")
    recorder = RerunRecorder(path)
    result = run_episode(recorder.wrap(policy), EPISODE, controller=default_controller(policy),
                         subscribers=[recorder])
    plain_policy = make_policy("hybrid")
    plain = run_episode(plain_policy, EPISODE, controller=default_controller(plain_policy))
    return path, result, plain


def test_recording_changes_nothing_in_the_episode(recorded):
    _, result, plain = recorded
    for key in plain.series:
        assert np.array_equal(plain.series[key], result.series[key], equal_nan=True), key


def test_every_step_entity_has_one_row_per_step_on_both_time_lines(recorded):
    path, result, _ = recorded
    steps = result.metrics["timesteps_run"] + 1
    entities = summarize(path)
    for entity in stream.STEP_ENTITIES:
        assert entities[entity].rows == steps, entity
    step, _ = timeline_values(path, stream.NORMAL_FORCE, "Scalars:scalars", stream.STEP)
    assert step.tolist() == list(range(steps))
    t, force = timeline_values(path, stream.NORMAL_FORCE, "Scalars:scalars", stream.SIM_TIME)
    assert np.allclose(t, result.series["t"], atol=1e-9)
    assert np.allclose(np.ravel(force), result.series["normal_force"])


def test_the_ft_reading_is_logged_at_each_new_100_hz_sample_with_the_sensor_values(recorded):
    path, result, _ = recorded
    tick_t = np.asarray(result.series["tick_t"])
    period = spec.SIM_HZ // spec.FT_HZ
    new_sample = (np.rint(tick_t * spec.SIM_HZ).astype(int) + SETTLE_TICKS) % period == 0
    assert summarize(path)[stream.FT_FORCE].rows == new_sample.sum() == pytest.approx(len(tick_t) / period, abs=1)
    t, force = timeline_values(path, stream.FT_FORCE, "Scalars:scalars", stream.SIM_TIME)
    assert np.allclose(t, tick_t[new_sample], atol=1e-9)
    fz = np.array([row[2] for row in force])
    assert np.allclose(-fz, np.asarray(result.series["tick_normal_force"])[new_sample], atol=1e-9)


def test_the_scene_arm_chunks_and_events_are_there(recorded):
    path, result, _ = recorded
    entities = summarize(path)
    for static in (stream.SKIN, stream.TARGET, stream.BED, f"{stream.ORGANS}/liver/ellipsoids",
                   f"{stream.ORGANS}/static/capsules", f"{stream.ORGANS}/kidney/ellipsoids"):
        assert entities[static].static, static
    with_visuals = {v.link for v in urdf_visuals(URDF_PATH)}
    for link in link_names(URDF_PATH):
        assert entities[f"{stream.ROBOT}/{link}"].rows == result.metrics["timesteps_run"] + 1, link
        assert any(e.startswith(f"{stream.ROBOT}/{link}/visual_") for e in entities) == (link in with_visuals)
    assert entities[stream.CHUNK].rows == result.metrics["policy_calls"] >= 1
    assert "Mesh3D:albedo_texture_buffer" in entities[stream.PROBE_BMODE].components
    _, texts = timeline_values(path, stream.EVENTS, "TextLog:text", stream.STEP)
    assert texts[-1][0] == (f"success at step {result.metrics['timesteps']}" if result.success
                         else f"stopped: {result.stop_reason}")


def test_a_vla_with_samm_has_its_alpha_at_every_step_and_a_scanner_has_none(recorded, tmp_path):
    torch = pytest.importorskip("torch")
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.normalize import compute_stats
    from vla.policy import VLAPolicy
    from vla.synthetic import SyntheticScans

    assert summarize(recorded[0])[stream.ALPHA].rows == 0  # hybrid: no SAMM
    torch.manual_seed(0)
    model = VLAModel(get_config("forceu-vla-tiny"), compute_stats(SyntheticScans(8, horizon=10, seed=0)))
    path = tmp_path / "vla.rrd"
    recorder = RerunRecorder(path, cameras=False)
    result = run_episode(recorder.wrap(VLAPolicy(model)), EpisodeSpec(task=2, subject=3, max_duration_s=0.5),
                         controller="position", subscribers=[recorder])
    _, alpha = timeline_values(path, stream.ALPHA, "Scalars:scalars", stream.STEP)
    alpha = np.ravel(alpha)
    samm = model.samm
    assert len(alpha) == result.metrics["timesteps_run"] + 1
    assert np.all((alpha >= samm.alpha_low - 1e-9) & (alpha <= samm.alpha_high + 1e-9))
    # off the skin the force is the sensor's noise (|f| << tau): alpha stays near its low end, as SAMM is built to
    lo = samm.alpha_low + (samm.alpha_high - samm.alpha_low) / (1 + np.exp(samm.tau.item() / samm.gamma.item()))
    assert alpha[0] == pytest.approx(lo, abs=0.02)
