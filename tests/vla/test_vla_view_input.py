"""The view input (VLAConfig.view_input, vla/view_input.py): off by default and then the model of before; on, it
starts as the model without it; its numbers are causal, reset per episode, and refused clearly where missing."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from twin import spec
from twin.views.planes import atlas_plane
from vla import view_input as V
from vla.bench import _observation
from vla.checkpoint import CheckpointError, load_model, save_checkpoint
from vla.config import VIEW_DIM, get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy
from vla.train import TrainError, _check_dataset

SHIPPED = "checkpoints/forceu-vla+pool-dagger"


def _segment(image):
    """A stand-in segmenter: classes from the grey level (0-5: the kidney 3 and vessels 4 among them)."""
    return (np.asarray(image) // 43).astype(np.uint8)


class _Quality:
    """A stand-in ImageQuality: the share of kidney pixels, shifted by where the located centre is."""

    def share(self, classes, task_id, T_atlas, T, centre=None):
        extra = 0.0 if centre is None else 0.01 * float(np.tanh(np.sum(centre)))
        return float(np.mean(classes == 3)) + extra


@pytest.fixture
def fake_perception(monkeypatch):
    monkeypatch.setattr(V, "shipped_perception", lambda: (_segment, _Quality()))


def _episode(n, seed=0, task=5):
    """n frames of a task: B-mode images, probe poses near the atlas plane (base frame), skin flags, context."""
    rng = np.random.default_rng(seed)
    T_atlas = atlas_plane(task, "normal").T_torso_probe
    from vla.label_fit import torso_in_base

    T_base_torso = torso_in_base("nominal")
    poses = []
    for _ in range(n):
        T = T_base_torso @ T_atlas
        T[:3, 3] += rng.normal(0, 0.004, 3)
        poses.append(T)
    images = rng.integers(0, 256, (n, 128, 128)).astype(np.uint8)
    return images, np.stack(poses), np.r_[False, np.ones(n - 1, bool)], T_atlas, T_base_torso


def _obs(config, image, T_base_probe, T_atlas, T_base_torso, task=5, seed=7, push_n=5.0):
    obs = _observation(config, 0)
    obs[spec.ULTRASOUND] = image
    state = np.zeros(spec.STATE_DIM, np.float32)
    state[6:9], state[9:12] = T_base_probe[:3, 3], spec.pose_log(T_base_probe)[3:]
    obs[spec.STATE], obs[spec.FORCE] = state, np.array([0, 0, -push_n, 0, 0, 0], np.float32)
    obs.update(dict(zip(V.CONTEXT_KEYS, (T_base_torso, T_atlas, task, seed))))
    return obs


def _view_model(config, scale=0.5, seed=0):
    """A view-input model whose view projection is not zero (so the numbers change the actions)."""
    torch.manual_seed(seed)
    model = VLAModel(dataclasses.replace(config, view_input=True)).eval()
    with torch.no_grad():
        model.view_proj.weight.normal_(0, scale)
    return model


def test_the_option_is_off_by_default_and_builds_nothing():
    config = get_config("forceu-vla-tiny")
    assert config.view_input is False and config.view_dim == 0 and VIEW_DIM == len(V.VIEW_INPUTS) == 6
    model = VLAModel(config)
    assert not [k for k in model.state_dict() if k.startswith("view")] and "view" not in model.stats
    policy = VLAPolicy(model, trace=False)
    assert policy.privileged is False and policy.privileges == ()
    with pytest.raises(ValueError, match="view_input"):
        get_config("forceu-vla-tiny", view_input="yes")


def test_a_checkpoint_without_the_field_loads_as_before():
    """The shipped checkpoint's config.json has no view_input: it loads with the option off, builds no view module,
    is not privileged, and its prefix carries no view (the forward of before; the golden VLA episode checks the
    actions of a shipped preset bit for bit)."""
    with open(f"{SHIPPED}/config.json") as fh:
        assert "view_input" not in fh.read()
    shipped = load_model(SHIPPED)
    assert shipped.config.view_input is False and not hasattr(shipped, "view_proj")
    policy = VLAPolicy(shipped, seed=5, trace=False)
    assert policy.privileged is False
    from vla.data import observation_to_batch

    with torch.inference_mode():
        cache = shipped.encode_prefix(observation_to_batch(_observation(shipped.config, 3), "cpu"))
    assert cache.view is None


@pytest.mark.parametrize("trace", [False, True])
def test_zero_initialised_view_input_answers_as_the_shipped_model(fake_perception, trace):
    """--init-from the shipped checkpoint: before any step the view model gives its actions bit for bit, whatever
    the view numbers (here varying from chunk to chunk)."""
    shipped = load_model(SHIPPED)
    model = VLAModel(dataclasses.replace(shipped.config, view_input=True),
                     {**shipped.stats, "view": {"mean": [0.1] * 6, "std": [2.0] * 6}}).eval()
    missing, unexpected = model.load_state_dict(shipped.state_dict(), strict=False)
    assert set(missing) == {"view_proj.weight", "view_proj.bias"} and not unexpected
    old, new = VLAPolicy(shipped, seed=11, trace=trace), VLAPolicy(model, seed=11, trace=trace)
    images, poses, _, T_atlas, T_torso = _episode(4)
    for k in range(4):
        obs = _obs(shipped.config, images[k], poses[k], T_atlas, T_torso)
        a, b = old.infer(obs)["actions"], new.infer(obs)["actions"]
        assert np.array_equal(a, b), k
    assert new._view.frames == 4 and np.any(new._view.tracker.best_score != 0)


def test_the_numbers_are_causal_and_fed_once_a_chunk():
    images, poses, skin, T_atlas, T_torso = _episode(12)
    quality = _Quality()
    first = V.episode_view_inputs(_segment, quality, images, poses, skin, 5, T_atlas, T_torso, stride=2)
    later = images.copy()
    later[7:] = 255 - later[7:]  # frames 7 onwards changed: the numbers of frames 0-6 must not move
    moved = poses.copy()
    moved[7:, :3, 3] += 0.01
    second = V.episode_view_inputs(_segment, quality, later, moved, skin, 5, T_atlas, T_torso, stride=2)
    assert np.array_equal(first[:7], second[:7])
    assert not np.array_equal(first[8:], second[8:])  # (and the change does reach the frames it should)
    assert np.array_equal(first[1::2], first[0::2])  # a frame between requests has the last request's numbers
    assert np.array_equal(first[0], [0, 0, 0, *first[0][3:]])  # off the skin: no score, nothing located


def test_the_numbers_are_view_features_columns():
    """The same frames fed to vla.view_features.ViewTracker give the same six columns (the label fit's)."""
    from controllers.perception.hilum import plane_distance
    from controllers.scanners.search import learned_score
    from vla.view_features import VIEW_FEATURES, ViewTracker

    images, poses, skin, T_atlas, T_torso = _episode(10)
    quality = _Quality()
    ours = V.episode_view_inputs(_segment, quality, images, poses, skin, 5, T_atlas, T_torso, stride=1)
    tracker = ViewTracker(quality, 5, T_atlas, images[0].shape)
    inv = np.linalg.inv(T_torso)
    theirs = np.stack([tracker.step(_segment(im) if s else None, inv @ T) for im, T, s in zip(images, poses, skin)])
    cols = [VIEW_FEATURES.index(name) for name in V.VIEW_INPUTS]
    assert np.allclose(ours, theirs[:, cols], atol=1e-4)
    assert ours[:, 2].any()  # a hilum was located on these frames
    T, p = poses[3], np.array([0.1, -0.2, 0.05])
    assert V.plane_distance(T, p) == plane_distance(T, p)
    assert V.view_score(0.7, 0.012) == learned_score(0.7, 0.012) and V.view_score(0.7, float("nan")) == 0.7


def test_reset_starts_a_new_episode(fake_perception):
    config = get_config("forceu-vla-tiny")
    model = _view_model(config)
    a_images, a_poses, _, T_atlas, T_torso = _episode(3, seed=1)
    b_images, b_poses, _, _, _ = _episode(3, seed=2)
    episode_b = [_obs(config, b_images[k], b_poses[k], T_atlas, T_torso, seed=9) for k in range(3)]
    policy = VLAPolicy(model, seed=4, trace=False)
    for k in range(3):
        policy.infer(_obs(config, a_images[k], a_poses[k], T_atlas, T_torso))
    carried = [policy.infer(o)["actions"] for o in episode_b]  # no reset: episode A's best view carries on
    policy.reset()
    assert policy._view is None
    after_reset = [policy.infer(o)["actions"] for o in episode_b]
    fresh_policy = VLAPolicy(model, seed=4, trace=False)
    fresh = [fresh_policy.infer(o)["actions"] for o in episode_b]
    assert all(np.array_equal(x, y) for x, y in zip(after_reset, fresh))
    assert not all(np.array_equal(x, y) for x, y in zip(carried, fresh))


def test_forks_keep_their_own_numbers_and_batch_as_single_calls(fake_perception):
    config = get_config("forceu-vla-tiny")
    model = _view_model(config)
    images, poses, _, T_atlas, T_torso = _episode(4, seed=3)
    leader = VLAPolicy(model, seed=2, trace=False)
    members = [leader.fork(), leader.fork()]
    singles = [leader.fork(), leader.fork()]
    for k in range(2):
        obs = [_obs(config, images[2 * m + k], poses[2 * m + k], T_atlas, T_torso) for m in range(2)]
        batched = leader.infer_batch(members, obs)
        one = [p.infer(o) for p, o in zip(singles, obs)]
        for x, y in zip(batched, one):
            assert np.allclose(x["actions"], y["actions"], atol=1e-6)
    assert members[0]._view is not members[1]._view and members[0]._view.frames == 2


def test_missing_view_inputs_are_refused_by_name(fake_perception, tmp_path):
    config = dataclasses.replace(get_config("forceu-vla-tiny"), view_input=True)
    model = _view_model(config)
    policy = VLAPolicy(model, trace=False)
    obs = _observation(config, 0)  # a public observation: no registration, atlas, task or seed
    with pytest.raises(V.ViewInputError, match="privileged/T_base_torso.*privileged/seed") as err:
        policy.infer(obs)
    assert isinstance(err.value, spec.SpecError) and policy._view is None  # refused before anything moved
    batch = {k: v for k, v in _batch(config).items() if k != "view"}
    with pytest.raises(V.MissingViewFeatures, match="'view'"):
        model.compute_loss(batch)
    with pytest.raises(TrainError, match="view numbers"):
        _check_dataset([{**{k: v[0] for k, v in batch.items() if k != "prompt"}, "prompt": "x"}], config)
    save_checkpoint(tmp_path / "ck", model)
    stats = json.loads((tmp_path / "ck" / "stats.json").read_text())
    assert "view" in stats and load_model(tmp_path / "ck").config.view_input is True
    del stats["view"]
    (tmp_path / "ck" / "stats.json").write_text(json.dumps(stats))
    with pytest.raises(CheckpointError, match="view"):
        load_model(tmp_path / "ck")


def _batch(config):
    from vla.data import collate
    from vla.synthetic import SyntheticScans

    items = [SyntheticScans(2, horizon=config.horizon, camera_size=config.camera_size, us_size=config.us_size,
                            seed=0)[i] for i in range(2)]
    batch = collate(items)
    batch["view"] = torch.zeros(2, 6)
    return batch


def test_a_view_model_trains_its_projection_from_the_first_step():
    config = dataclasses.replace(get_config("forceu-vla-tiny"), view_input=True)
    torch.manual_seed(0)
    model = VLAModel(config)
    batch = _batch(config)
    batch["view"] = torch.randn(2, 6)
    loss, _ = model.compute_loss(batch, generator=torch.Generator().manual_seed(0))
    loss.backward()
    assert model.view_proj.weight.grad.abs().sum() > 0  # zero weights, yet a gradient: it can learn


def test_view_stats_count_only_the_rows_given():
    x = np.array([[1.0] * 6, [3.0] * 6, [100.0] * 6])
    stats = V.view_stats(x, np.array([True, True, False]))
    assert stats["mean"] == [2.0] * 6 and stats["std"] == [1.0] * 6
    with pytest.raises(ValueError, match="NaN"):
        V.view_stats(np.full((2, 6), np.nan))


def test_a_roots_numbers_are_its_episodes_numbers_stored_and_joined(tmp_path):
    """vla.view_input_data: per episode of a frame store, in its registration; stored, read back, joined to items."""
    from types import SimpleNamespace

    from vla.view_input_data import WithView, episode_context, load_view_inputs, root_view_inputs, save_view_inputs

    metas = [dict(task_id=5, body_type="normal", lying_position="nominal", seed=3),
             dict(task_id=5, body_type="obese", lying_position="higher", seed=4)]
    parts, expected = [], []
    for e, meta in enumerate(metas):
        images, poses, _, _, _ = _episode(5, seed=e)
        task, T_atlas, T_est = episode_context(meta)
        state = np.zeros((5, 12), np.float32)
        state[:, 6:9] = poses[:, :3, 3]
        state[:, 9:12] = [spec.pose_log(T)[3:] for T in poses]
        force = np.tile(np.float32([0, 0, -5, 0, 0, 0]), (5, 1))
        force[0, 2] = 0.0  # the first frame off the skin
        parts.append((images, state, force, np.full(5, e)))
        exact = np.stack([V.probe_pose(s) for s in state])
        expected.append(V.episode_view_inputs(_segment, _Quality(), images, exact, -force[:, 2] >= 0.8, task, T_atlas,
                                              T_est, stride=2))
    store = SimpleNamespace(**{k: np.concatenate([p[i] for p in parts])
                               for i, k in enumerate(("ultrasound", "state", "force", "episode"))})
    values = root_view_inputs(store, metas, 2, (_segment, _Quality()))
    assert np.array_equal(values, np.concatenate(expected)) and not np.array_equal(expected[0], expected[1])
    path = tmp_path / "view-x-s2.npy"
    save_view_inputs(path, values)
    assert np.array_equal(load_view_inputs(path, 10), values)
    with pytest.raises(ValueError, match="holds \\(10, 6\\).*the root 9 frames"):
        load_view_inputs(path, 9)

    frames = store.episode  # (WithView checks the frame count against len(dataset.store))

    class Items:
        store, indices = frames, np.arange(10)

        def __len__(self):
            return 10

        def __getitem__(self, i):
            return {"state": torch.zeros(12)}

    joined = WithView(Items(), [values[:5], values[5:]])
    assert torch.equal(joined[7]["view"], torch.from_numpy(values[7]))
