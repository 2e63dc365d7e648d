"""Retry on stall: the wrapper lifts off after the stall time in contact, hands back to the policy with a fresh
seed, and ``vla:PATH?retry=S`` is an arm of its own."""

import numpy as np
import pytest
from forceu_policy_peers import Presser

from scenarios.policies.retry import RETRY_SEED_STRIDE, RetryOnStall
from twin.spec import ACTION_DIM, FORCE, STATE


class Stuck:
    """A scripted learner that stays on the skin: it never lifts, and records the seed of each reset."""

    replan_steps = 2

    def __init__(self, seed=7):
        self.seed, self.resets, self.calls = seed, [], 0

    def reset(self):
        self.resets.append(self.seed)

    def infer(self, obs):
        self.calls += 1
        return {"actions": np.full((10, ACTION_DIM), 1e-4, np.float32)}


def _obs(z_m, force_n):
    state = np.zeros(12, np.float32)
    state[8] = z_m
    force = np.zeros(6, np.float32)
    force[2] = -force_n  # the probe-axis push is -Fz
    return {STATE: state, FORCE: force}


def test_a_scripted_stall_lifts_off_then_re_approaches_with_a_fresh_seed():
    inner = Stuck(seed=7)
    policy = RetryOnStall(inner, stall_s=2.0, lift_m=0.03, lift_speed_m_s=0.03)
    assert inner.resets == [7]
    calls_in_contact = 0
    while policy.retries == 0:  # on the skin at 5 N: each call's two executed steps count 2/15 s of contact
        reply = policy.infer(_obs(0.10, 5.0))
        calls_in_contact += 1
        assert calls_in_contact < 100
    assert calls_in_contact - 1 == 15  # 15 calls x 2 steps / 15 Hz = 2 s: the 16th call starts the lift
    assert inner.calls == 15
    z, lifts = 0.10, []
    while True:  # the probe rises as commanded; off the skin once it has risen 5 mm
        reply = policy.infer(_obs(z, 5.0 if z < 0.105 else 0.0))
        if inner.calls > 15:
            break
        lifts.append(reply["actions"])
        z += -float(reply["actions"][:, 2].sum())  # probe z points into the tissue: -dz lifts it
    assert all(a.shape == (2, ACTION_DIM) and (a[:, 2] < 0).all() and not a[:, [0, 1, 3, 4, 5]].any()
               for a in lifts)
    assert z - 0.10 >= 0.03  # it lifted by lift_m before handing back
    assert inner.resets == [7, 7 + RETRY_SEED_STRIDE]  # the re-approach samples with a fresh noise seed
    assert policy.retries == 1 and reply["actions"].shape == (10, ACTION_DIM)  # the learner's own chunk again
    policy.reset()
    assert inner.resets[-1] == 7 and policy.retries == 0  # a new episode: the policy's own seed


def test_contact_time_adds_up_across_touches_and_free_space_never_counts():
    inner = Stuck()
    policy = RetryOnStall(inner, stall_s=2.0)
    for k in range(40):  # every other call on the skin: 20 x 2 steps / 15 Hz = 2.7 s in contact
        policy.infer(_obs(0.10, 5.0 if k % 2 else 0.0))
    assert policy.retries == 1  # 2.7 s > 2 s
    fresh = RetryOnStall(Stuck(), stall_s=2.0)
    for _ in range(40):
        fresh.infer(_obs(0.10, 0.3))  # below the contact threshold (0.8 N): never in contact
    assert fresh.retries == 0


class Varied(Stuck):
    """A scripted learner whose every chunk differs (so a changed or re-made reply would show)."""

    def infer(self, obs):
        self.calls += 1
        return {"actions": np.full((10, ACTION_DIM), 1e-4 * self.calls, np.float32)}


def test_before_the_stall_time_every_reply_is_the_policy_s_own_and_the_seed_its_own():
    # what scenarios.dataset.retry_pairing relies on: an episode shorter than the stall time is the plain one
    inner, twin = Varied(seed=11), Varied(seed=11)
    policy = RetryOnStall(inner, stall_s=2.0)
    for k in range(15):  # 15 calls x 2 steps / 15 Hz = 2 s in contact: the stall time is reached, not passed
        obs = _obs(0.10, 5.0 if k % 3 else 0.0)
        reply, plain = policy.infer(obs), twin.infer(obs)
        assert np.array_equal(reply["actions"], plain["actions"]) and set(reply) == set(plain)
    assert policy.retries == 0 and inner.resets == [11] and inner.seed == twin.seed


@pytest.mark.parametrize("kwargs", [{"stall_s": 0}, {"stall_s": -1}, {"lift_m": float("nan")},
                                    {"max_retries": -1}])
def test_bad_retry_settings_are_refused(kwargs):
    with pytest.raises(ValueError, match="retry|max_retries"):
        RetryOnStall(Stuck(), **kwargs)


def test_vla_retry_is_its_own_arm(tmp_path):
    import torch

    from scenarios.policies.registry import PolicyArgumentError, make_policy
    from scenarios.sweep.engine import Arm, arm_labels
    from vla.checkpoint import save_checkpoint
    from vla.config import get_config
    from vla.model import VLAModel
    from vla.policy import VLAPolicy

    torch.manual_seed(0)
    path = tmp_path / "tiny"
    save_checkpoint(path, VLAModel(get_config("forceu-vla-tiny")))
    plain, retry = make_policy(f"vla:{path}"), make_policy(f"vla:{path}?retry=20&noise_scale=0.5")
    assert isinstance(plain, VLAPolicy) and not isinstance(plain, RetryOnStall)
    assert isinstance(retry, RetryOnStall) and retry.stall_s == 20.0 and retry.inner.noise_scale == 0.5
    assert retry.controller == plain.controller == "position" and retry.metadata["retry_stall_s"] == 20.0
    arms = [Arm(f"vla:{path}", "position"), Arm(f"vla:{path}?retry=20", "position")]
    labels = arm_labels(arms)
    assert labels == ["vla:tiny", "vla:tiny?retry=20"]  # never mixed into the headline arm
    with pytest.raises(PolicyArgumentError, match="retry"):
        make_policy(f"vla:{path}?retry=0")
    with pytest.raises(PolicyArgumentError, match="retry=SECONDS"):
        make_policy(f"vla:{path}?retry_lift_m=0.05")


def test_on_the_twin_a_stalled_scan_lifts_off_and_lands_again():
    from scenarios.runner.episode import EpisodeSpec, run_episode

    inner = Presser(seed=3)
    policy = RetryOnStall(inner, stall_s=1.0, lift_m=0.03)
    result = run_episode(policy, EpisodeSpec(task=2, subject=1, seed=5, start_direction=3, max_duration_s=7.0),
                         controller="position", record=True)
    push = np.array([-float(f[FORCE][2]) for f in result.frames])
    z = np.array([float(f[STATE][8]) for f in result.frames])
    touch = int(np.argmax(push > 0.8))
    lift_off = touch + int(np.argmax(push[touch:] < 0.8))
    again = lift_off + int(np.argmax(push[lift_off:] > 0.8))
    assert 0 < touch < lift_off < again  # on the skin, off it, on it again
    assert push[again] > 0.8 and policy.retries >= 1
    assert z[lift_off:again].max() - z[lift_off] > 0.02  # lifted by centimetres before the re-approach
    assert inner.resets[:3] == [3, 3, 3 + RETRY_SEED_STRIDE]  # built, episode start, the retry's fresh seed
