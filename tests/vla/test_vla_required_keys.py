"""A checkpoint without ultrasound does not ask for the B-mode image, and answers the same without it."""

import numpy as np
import pytest
import torch

from scenarios.runner.setup import needs
from twin import spec
from vla.bench import _observation
from vla.config import get_config
from vla.model import VLAModel
from vla.policy import VLAPolicy


def _policy(name: str) -> VLAPolicy:
    torch.manual_seed(0)
    return VLAPolicy(VLAModel(get_config(name, size="tiny")).eval(), seed=3)


@pytest.mark.parametrize("name", ["pi0.5", "pi0"])
def test_a_model_without_ultrasound_answers_the_same_without_the_image(name):
    policy = _policy(name)
    assert policy.config.ultrasound == "none"
    assert not needs(policy, spec.ULTRASOUND) and all(needs(policy, k) for k in spec.OBS_KEYS
                                                      if k != spec.ULTRASOUND)
    obs = _observation(policy.config, 0)
    assert obs[spec.ULTRASOUND].any()  # a real image, not the blank the policy fills in
    with_image, without = [], []
    for chunks, request in ((with_image, obs), (without, {k: v for k, v in obs.items() if k != spec.ULTRASOUND})):
        policy.reset()
        chunks.extend(policy.infer(dict(request))["actions"] for _ in range(3))
    for a, b in zip(with_image, without):
        assert np.array_equal(a, b)  # bit for bit: the prefix never reads the image
    assert not np.array_equal(with_image[0], with_image[1])


def test_a_model_with_ultrasound_asks_for_every_key_and_refuses_a_request_without_the_image():
    policy = _policy("forceu-vla")
    assert policy.required_keys is None and needs(policy, spec.ULTRASOUND)
    obs = {k: v for k, v in _observation(policy.config, 0).items() if k != spec.ULTRASOUND}
    with pytest.raises(spec.SpecError):
        policy.infer(obs)
