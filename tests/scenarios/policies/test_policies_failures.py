"""A policy failing mid-episode (issue 35, items 11 and 12): a plug-in's exception and a policy server that dies
are clean errors (`forceu run: error: ...`, exit 2), and the episode's metrics and files are still written."""

import json

import numpy as np
import pytest
import websockets.exceptions
import websockets.sync.client
from forceu_policy_peers import EchoChunk, free_port, spec_obs, start_serve, stop

from scenarios.cli import main as forceu
from scenarios.policies.failsafe import HoldOnFailure
from scenarios.policies.registry import make_policy
from scenarios.policies.remote import RemotePolicy, RemotePolicyError
from scenarios.policies.server import PolicyServer
from scenarios.policies.wrappers import PluginFailedError
from twin.spec import ACTION_DIM

RUN = ["--task", "2", "--subject", "0", "--max-duration", "1.5", "--breathing", "none"]


class BreaksOnCall:
    """Holds still, then raises a plain exception on call ``n`` (a plug-in's own bug)."""

    required_keys = ("observation/state",)

    def __init__(self, n: int = 3):
        self.n, self.calls = int(n), 0

    def reset(self) -> None:
        self.calls = 0

    def infer(self, obs):
        self.calls += 1
        if self.calls >= self.n:
            raise ZeroDivisionError("division by zero in my plug-in")
        return {"actions": np.zeros((1, ACTION_DIM))}


def test_a_plugin_exception_names_the_plugin_and_its_line_not_the_twin():
    policy = make_policy(f"{__name__}:BreaksOnCall?n=1")
    with pytest.raises(PluginFailedError, match=r"BreaksOnCall' raised ZeroDivisionError in infer at .*"
                                                r"test_policies_failures.py:\d+ in infer: division by zero"):
        policy.infer(spec_obs(0))


def test_hold_on_failure_holds_after_the_first_answer_and_raises_on_the_first():
    guarded = HoldOnFailure(make_policy(f"{__name__}:BreaksOnCall?n=2"))
    assert guarded.infer(spec_obs(0))["actions"].shape == (1, 6)
    held = guarded.infer(spec_obs(1))
    assert held["hold"] and "ZeroDivisionError" in held["error"] and guarded.failed_at_call == 2
    again = guarded.infer(spec_obs(2))
    assert again["hold"] and "error" not in again and not np.any(again["actions"])
    assert guarded.inner.calls == 2  # not called again once failed
    first = HoldOnFailure(make_policy(f"{__name__}:BreaksOnCall?n=1"))
    with pytest.raises(PluginFailedError):
        first.infer(spec_obs(0))


def test_forceu_run_with_a_plugin_that_raises_is_a_clean_error_and_writes_the_episode(tmp_path, capsys):
    out = tmp_path / "run"
    code = forceu(["run", "--policy", f"{__name__}:BreaksOnCall?n=4", *RUN, "--json", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2, captured.err
    assert captured.err.startswith("forceu run: error: ") and "failed at policy call 4" in captured.err
    assert "ZeroDivisionError" in captured.err and "Traceback" not in captured.err
    metrics = json.loads(captured.out.strip().splitlines()[-1])
    assert metrics["interventions"].get("policy_error") == 1 and metrics["stop_reason"] == "time_limit"
    assert json.loads((out / "metrics.json").read_text())["timesteps_run"] == metrics["timesteps_run"]


def test_forceu_run_when_the_policy_server_dies_mid_episode(tmp_path, capsys):
    proc, info = start_serve("forceu_policy_peers:ExitsOnCall?n=4", free_port())
    try:
        code = forceu(["run", "--policy", f"{info['url']}?reconnect_timeout_s=0.5", *RUN, "--out", str(tmp_path),
                       "--video", str(tmp_path / "episode.mp4")])
    finally:
        stop(proc)
    err = capsys.readouterr().err
    assert code == 2 and "forceu run: error: " in err and "failed at policy call 4" in err, err
    assert "Traceback" not in err and "policy server" in err, err
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["interventions"].get("policy_error") == 1
    assert (tmp_path / "force.png").is_file() and (tmp_path / "episode.mp4").stat().st_size > 0


def test_an_unexpected_websocket_failure_is_a_remote_policy_error(monkeypatch):
    with PolicyServer(EchoChunk(horizon=2), port=0) as server:
        remote = RemotePolicy(server.url, reconnect_timeout_s=0.5)
        assert remote.infer(spec_obs(1))["actions"].shape == (2, 6)

        def broken(*args, **kwargs):
            raise websockets.exceptions.ConnectionClosedError(None, None)

        monkeypatch.setattr(remote._ws, "recv", broken)
        monkeypatch.setattr(websockets.sync.client, "connect", broken)  # and every reconnection fails so
        with pytest.raises(RemotePolicyError, match="no policy server answered|went away"):
            remote.infer(spec_obs(2))
