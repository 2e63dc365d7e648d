"""forceu serve against bad input (issue 35): dtypes converted or refused, image sizes, control frames, and a
policy's non-finite reply never sent."""

import numpy as np
import pytest
import websockets.exceptions
import websockets.sync.client
from forceu_policy_peers import EchoChunk, spec_obs

from scenarios.policies import codec
from scenarios.policies.frames import check_observation_frame, control_problem, reply_problem
from scenarios.policies.remote import CONNECT_COMPAT, RESET_CONTROL, RemotePolicy, RemotePolicyError
from scenarios.policies.server import PolicyServer
from twin.spec import ACTION_DIM, FORCE, SIDE_IMAGE, STATE, ULTRASOUND, WRIST_IMAGE


class DtypeSpy(EchoChunk):
    """EchoChunk that remembers the dtypes of state and force it was given."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.dtypes = []

    def infer(self, obs):
        self.dtypes.append((obs[STATE].dtype, obs[FORCE].dtype))
        return super().infer(obs)


class ForceGain:
    """Actions proportional to the force reading (1e10 per N): a huge but finite force gives inf actions, as
    a network's NaN does for force 1e30."""

    calls = 0

    def reset(self) -> None:
        pass

    def infer(self, obs):
        self.calls += 1
        with np.errstate(over="ignore"):
            actions = np.tile(obs[FORCE].astype(np.float32) * np.float32(1e10), (2, 1))
        return {"actions": actions[:, :ACTION_DIM]}


class Announcing(EchoChunk):
    """EchoChunk that announces the image sizes it reads (as VLAPolicy.metadata does)."""

    metadata = {"camera_size": [96, 96], "us_size": [128, 128]}


def _open(server):
    ws = websockets.sync.client.connect(server.url, compression=None, proxy=None, open_timeout=5,
                                        **CONNECT_COMPAT)
    codec.unpackb(ws.recv(timeout=5))
    return ws


@pytest.fixture
def spy():
    policy = DtypeSpy(horizon=3)
    with PolicyServer(policy, port=0, name="spy") as server:
        yield server, policy


def test_float64_and_float16_state_and_force_reach_the_policy_as_float32(spy):
    server, policy = spy
    with RemotePolicy(server.url) as remote:
        for dtype in (np.float64, np.float16):
            obs = spec_obs(2)
            obs[STATE], obs[FORCE] = obs[STATE].astype(dtype), obs[FORCE].astype(dtype)
            np.testing.assert_array_equal(remote.infer(obs)["actions"][:, 2], 2)
    assert policy.dtypes == [(np.float32, np.float32)] * 2


def test_a_float64_value_beyond_float32_range_is_refused_not_made_inf(spy):
    server, policy = spy
    with RemotePolicy(server.url) as remote:
        obs = spec_obs(1)
        obs[FORCE] = np.array([0, 0, 1e300, 0, 0, 0], np.float64)
        with pytest.raises(RemotePolicyError, match="beyond float32's range"):
            remote.infer(obs)
    assert policy.calls == 0


@pytest.mark.parametrize("key, shape, message", [
    (WRIST_IMAGE, (1, 1, 3), "each side must be 8-1024 px"),
    (SIDE_IMAGE, (2000, 2000, 3), "each side must be 8-1024 px"),
    (ULTRASOUND, (1, 1), "each side must be 8-1024 px"),
])
def test_images_outside_the_size_range_are_refused(spy, key, shape, message):
    server, policy = spy
    ws = _open(server)
    try:
        obs = spec_obs(1)
        obs[key] = np.zeros(shape, np.uint8)
        ws.send(codec.packb(obs))
        reply = ws.recv(timeout=10)
        assert isinstance(reply, str) and reply.startswith("invalid observation: ") and message in reply, reply
        ws.send(codec.packb(spec_obs(2)))  # the connection stays open
        assert codec.unpackb(ws.recv(timeout=5))["actions"].shape == (3, 6)
    finally:
        ws.close()
    assert policy.calls == 1


def test_a_policy_that_announces_its_sizes_gets_only_those():
    policy = Announcing(horizon=2)
    with PolicyServer(policy, port=0) as server, RemotePolicy(server.url) as remote:
        obs = spec_obs(1)
        obs[WRIST_IMAGE] = np.zeros((64, 64, 3), np.uint8)
        with pytest.raises(RemotePolicyError, match="'observation/wrist_image' is 64x64 px, the policy reads 96x96"):
            remote.infer(obs)
        assert remote.infer(spec_obs(2))["actions"].shape == (2, 6)
    assert policy.calls == 1


@pytest.mark.parametrize("frame, message", [
    ({RESET_CONTROL: "stop"}, "unknown control 'stop'"),
    ({RESET_CONTROL: 1}, "unknown control 1"),
    ({RESET_CONTROL: True, **spec_obs(1)}, "unknown control True"),
    ({RESET_CONTROL: "reset", **spec_obs(1)}, "a control frame holds only '__forceu_ctrl__'"),
])
def test_control_frames_other_than_reset_are_refused_and_never_reach_the_policy(spy, frame, message):
    server, policy = spy
    ws = _open(server)
    try:
        ws.send(codec.packb(frame))
        reply = ws.recv(timeout=5)
        assert isinstance(reply, str) and reply.startswith("invalid control frame: ") and message in reply, reply
        ws.send(codec.packb({RESET_CONTROL: "reset"}))
        assert codec.unpackb(ws.recv(timeout=5)) == {"__ack__": "reset"}
    finally:
        ws.close()
    assert policy.calls == 0 and policy.resets == 1


def test_a_non_finite_reply_is_never_sent_the_client_gets_the_error_and_1011():
    policy = ForceGain()
    with PolicyServer(policy, port=0, name="gain") as server:
        ws = _open(server)
        obs = spec_obs(1, force_n=3e38)  # finite float32, as in the issue
        ws.send(codec.packb(obs))
        reply = ws.recv(timeout=5)
        assert isinstance(reply, str) and reply.startswith("policy failure: policy gain returned non-finite values"), \
            reply
        assert "Traceback" not in reply
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            ws.recv(timeout=5)
        assert closed.value.rcvd.code == 1011
        with RemotePolicy(server.url) as remote:
            assert np.all(np.isfinite(remote.infer(spec_obs(1, force_n=5.0))["actions"]))
            with pytest.raises(RemotePolicyError, match="non-finite values \\(NaN or inf\\) in 'actions'"):
                remote.infer(obs)
        assert server.failures == 2


def test_reply_and_control_checks_name_the_problem():
    assert reply_problem({"actions": np.zeros((2, 6))}) is None
    assert "non-finite" in reply_problem({"actions": [[0, 0, float("nan"), 0, 0, 0]]})
    assert "non-finite" in reply_problem({"actions": np.zeros((1, 6)), "force_targets": [np.inf]})
    assert "expected a dict" in reply_problem([1, 2])
    assert reply_problem({"actions": np.zeros((1, 6)), "note": ["ragged", [1, 2]]}) is None
    assert control_problem({RESET_CONTROL: "reset"}) is None
    obs, problem = check_observation_frame(spec_obs(1), None)
    assert problem is None and obs[STATE].dtype == np.float32
