"""The episode runner: any policy on any controller, recorded frames, privileged keys, supervisor in the loop."""

import time

import numpy as np
import pytest

from controllers.barrier import contact_force_magnitude
from controllers.safety import SafetyLimits
from controllers.tissue_bound import TissueBound
from scenarios.runner.episode import EpisodeSpec, run_episode
from twin import spec


class Press:
    """Push along the probe axis (and slide a little) with or without force targets."""

    required_keys = (spec.STATE, spec.FORCE)

    def __init__(self, dz=0.002, dx=0.0, horizon=5, force=None, privileged=False, sleep_s=0.0, nan=False):
        self.dz, self.dx, self.horizon, self.force = dz, dx, horizon, force
        self.privileged, self.sleep_s, self.nan = privileged, sleep_s, nan
        self.seen: list[set] = []

    def reset(self):
        self.seen = []

    def infer(self, obs):
        self.seen.append(set(obs))
        time.sleep(self.sleep_s)
        a = np.zeros((self.horizon, 6))
        a[:, 0] = self.dx
        a[:, 2] = self.dz if -obs[spec.FORCE][2] < 4.0 else 0.0
        if self.nan:
            a[0, 0] = np.nan
        reply = {"actions": a}
        if self.force is not None:
            reply["force_targets"] = np.full(self.horizon, self.force)
        return reply


SHORT = dict(task=1, subject=0, seed=0, max_duration_s=3.0)


@pytest.mark.parametrize("controller", ["position", "hybrid", "admittance"])
def test_any_chunk_policy_runs_on_any_controller(controller):
    r = run_episode(Press(dz=0.004, force=5.0), EpisodeSpec(**SHORT), controller=controller)
    m = r.metrics
    for key in ("success", "timesteps", "force_mean_n", "force_std_n", "force_rmse_n", "force_peak_n",
                "force_in_band_frac", "protective_stops", "interventions", "policy_latency_ms", "duration_s",
                "time_above_15n_s", "body_type"):
        assert key in m
    assert m["controller"] == controller and m["body_type"] == "slim"
    assert r.series["stage"].max() == 1 and m["contact_s"] > 0.2  # it reached the skin
    assert m["force_peak_n"] < 18.0 and m["protective_stops"] == 0  # the soft-limit barrier holds (~15 N)
    assert len(r.series["t"]) == len(r.series["normal_force"]) == m["timesteps_run"] + 1
    k = np.arange(len(r.series["t"]))
    np.testing.assert_allclose(r.series["t"], k / spec.POLICY_HZ, atol=0.51 / spec.SIM_HZ)  # on the tick grid


def test_recorded_frames_follow_the_dataset_convention():
    # this press slides while the soft barrier holds it: the supervisor's contact slew (issue 35) would ramp each
    # re-step of that held velocity and the slide with it (realised 0.43 of 1 mm a step); the convention is about
    # recording and tracking, so the slew is out of the way here and tested in tests/controllers
    r = run_episode(Press(dz=0.003, dx=0.001), EpisodeSpec(**SHORT), controller="position", record=True,
                    safety=SafetyLimits(contact_accel_m_s2=1e6))
    frames = r.frames
    assert len(frames) == len(r.series["t"])
    for f in frames[:3]:
        assert f[spec.WRIST_IMAGE].shape == (96, 96, 3) and f[spec.WRIST_IMAGE].dtype == np.uint8
        assert f[spec.SIDE_IMAGE].shape == (96, 96, 3) and f[spec.ULTRASOUND].shape == (128, 128)
        assert f[spec.STATE].dtype == np.float32 and f[spec.STATE].shape == (12,)
        assert f[spec.FORCE].dtype == np.float32 and f[spec.FORCE].shape == (6,)
        assert f[spec.ACTION].dtype == np.float32 and f[spec.ACTION].shape == (6,)
        assert isinstance(f[spec.PROMPT], str) and not any(k.startswith(spec.PRIVILEGED_PREFIX) for k in f)
    stamps = np.array([f["timestamp"] for f in frames])
    np.testing.assert_allclose(stamps, np.arange(len(frames)) / 15, atol=0.51 / spec.SIM_HZ)
    assert [f[spec.STAGE] for f in frames] == list(r.series["stage"])
    # the recorded action is the increment the policy commanded for that step (what a policy must output), and
    # the position controller realises it: each measured pose follows from the previous within tracking error
    import pinocchio as pin

    def pose(f):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = pin.exp3(f[spec.STATE][9:].astype(float)), f[spec.STATE][6:9]
        return T

    commanded = np.array([f[spec.ACTION] for f in frames[:-1]])
    assert np.allclose(commanded[:, 0], 0.001) and np.all(np.isclose(commanded[:, 2], 0.0) | np.isclose(commanded[:, 2], 0.003))
    realised = [np.linalg.inv(pose(f0)) @ pose(f1) for f0, f1 in zip(frames[5:-1], frames[6:])]
    assert np.median([abs(T[0, 3] - 0.001) for T in realised]) < 2e-4  # 1 mm per step commanded and realised
    assert np.abs(frames[-1][spec.ACTION]).max() == 0.0


def test_privileged_keys_and_cameras_only_where_wanted():
    plain, priv = Press(), Press(privileged=True)
    run_episode(plain, EpisodeSpec(**{**SHORT, "max_duration_s": 0.5}), controller="position")
    run_episode(priv, EpisodeSpec(**{**SHORT, "max_duration_s": 0.5}), controller="position")
    assert plain.seen and not any(k.startswith(spec.PRIVILEGED_PREFIX) for keys in plain.seen for k in keys)
    assert all("privileged/standard_plane" in keys and "privileged/plane_quality" in keys for keys in priv.seen)
    assert all(spec.WRIST_IMAGE not in keys and spec.SIDE_IMAGE not in keys for keys in plain.seen)  # not needed
    everything = Press()
    everything.required_keys = None
    run_episode(everything, EpisodeSpec(**{**SHORT, "max_duration_s": 0.2}), controller="position")
    assert all(set(spec.OBS_KEYS) <= keys for keys in everything.seen)


def test_cameras_are_rendered_only_when_the_policy_is_asked_and_change_nothing(monkeypatch):
    """A policy that re-plans every 3 steps sees both cameras at each call; between calls none is rendered (a
    rendering costs ~8 ms and nobody looks at it), and the episode is the same as with a rendering every step."""
    from scenarios.runner import setup as S
    from twin.world import ScannerWorld

    class Looks(Press):
        required_keys = None
        replan_steps = 3

    calls = []
    render = ScannerWorld.render_camera
    monkeypatch.setattr(ScannerWorld, "render_camera", lambda self, *a, **k: calls.append(a[0]) or render(self, *a, **k))
    episode = EpisodeSpec(**{**SHORT, "max_duration_s": 1.0})
    lazy = Looks(dz=0.003)
    r = run_episode(lazy, episode, controller="position")
    assert len(lazy.seen) == 5 and all({spec.WRIST_IMAGE, spec.SIDE_IMAGE} <= keys for keys in lazy.seen)
    # 16 steps: calls at steps 0, 3, 6, 9, 12; step 15 is due too, but the episode ends there (time limit)
    assert len(r.series["t"]) == 16 and sorted(calls) == ["side"] * 6 + ["wrist"] * 6
    observation = S.observation
    monkeypatch.setattr(S, "observation", lambda *a, **k: observation(*a, **{**k, "due": True}))
    calls.clear()
    eager = run_episode(Looks(dz=0.003), episode, controller="position")
    assert len(calls) == 2 * len(r.series["t"])  # every step, as before
    assert {k: v for k, v in eager.metrics.items() if "latency" not in k and "wall" not in k} == \
        {k: v for k, v in r.metrics.items() if "latency" not in k and "wall" not in k}
    for key, series in r.series.items():
        np.testing.assert_array_equal(series, eager.series[key], err_msg=key)


def test_non_finite_actions_and_late_answers_make_the_robot_hold():
    r = run_episode(Press(dx=0.003, nan=True), EpisodeSpec(**{**SHORT, "max_duration_s": 1.0}), controller="position")
    calls = r.metrics["policy_calls"]
    assert r.metrics["interventions"]["action_rejected"] == calls
    assert np.ptp(r.series["probe_x_m"]) < 1e-4 and np.ptp(r.series["probe_y_m"]) < 1e-4
    slow = Press(dx=0.003, sleep_s=0.03)
    r = run_episode(slow, EpisodeSpec(**{**SHORT, "max_duration_s": 0.6}), controller="hybrid",
                    safety=SafetyLimits(deadline_s=0.01))
    assert r.metrics["interventions"]["deadline"] == r.metrics["policy_calls"] >= 2
    assert r.metrics["policy_latency_ms"]["median"] >= 30.0
    assert np.ptp(r.series["probe_y_m"]) < 1e-4


class StopForce:
    """Watches the F/T force's magnitude on every tick's state (what the supervisor's stop compares with the
    hard limit) and keeps the one of the tick whose status was the stop's first."""

    def __init__(self):
        self.at_stop_n = None

    def on_tick(self, world, state, status):
        if self.at_stop_n is None and status.code == "protective_stop":
            self.at_stop_n = contact_force_magnitude(state)


def test_a_protective_stop_ends_the_episode_after_the_retract():
    pusher = Press(dz=0.01)
    pusher.infer_orig = pusher.infer
    pusher.infer = lambda obs: {"actions": np.tile([0, 0, 0.01, 0, 0, 0], (5, 1))}  # ignores the force
    limits = SafetyLimits(soft_force_n=25.0, tissue=TissueBound(force_limit_n=300.0), flange=None, held=None)
    watch = StopForce()  # the FT 300-S's 25 N stop (the flange check stops sooner, the governor holds at 7 N)
    r = run_episode(pusher, EpisodeSpec(**{**SHORT, "max_duration_s": 8.0}), controller="position", safety=limits,
                    subscribers=[watch])
    m = r.metrics
    assert m["stop_reason"] == "protective_stop" and m["protective_stops"] == 1 and not r.success
    # the stop fires on the force's magnitude reaching the hard limit (not on a rate, the flange or an F/T fault);
    # the probe-axis component it has beside it (force_peak_n) can stay a few mN under 25 N on a slightly tilted press
    assert not {"force_rate", "flange_force", "ft_zero", "ft_stale", "ft_saturated"} & set(m["interventions"])
    assert limits.hard_force_n <= watch.at_stop_n < 32.0
    # the measured breach is the magnitude's too: the tick whose reading the stop was decided on
    assert m["measured_force_breach_s"] is not None
    assert m["protective_stop_s"] - 0.01 <= m["measured_force_breach_s"] <= m["protective_stop_s"] + 1e-9
    assert r.series["tick_normal_force"][-1] < 1.0  # retracted off the skin
    assert m["time_above_15n_s"] > 0.0


def test_success_is_the_plane_held_one_second_in_band_and_episodes_are_reproducible():
    from scenarios.policies.registry import make_policy

    runs = [run_episode(make_policy("expert"), EpisodeSpec(task=1, subject=0, seed=3), controller="hybrid")
            for _ in range(2)]
    r = runs[0]
    assert r.success and r.stop_reason == "success"
    k = r.metrics["timesteps"]
    assert k == len(r.series["t"]) - 1
    tail = slice(k - 14, k + 1)  # 15 samples at 15 Hz: one second
    assert r.series["plane_ok"][tail].all() and r.series["in_band"][tail].all() and r.series["stage"][tail].all()
    assert not (r.series["plane_ok"][k - 15] and r.series["in_band"][k - 15] and r.series["stage"][k - 15])
    np.testing.assert_array_equal(runs[0].series["tick_normal_force"], runs[1].series["tick_normal_force"])


def test_setup_errors_name_the_valid_options():
    from scenarios.runner.setup import EpisodeSetupError

    with pytest.raises(EpisodeSetupError, match="lying position"):
        run_episode(Press(), EpisodeSpec(task=1, subject=0, lying_position="sideways"))
    with pytest.raises(EpisodeSetupError, match="start_direction"):
        run_episode(Press(), EpisodeSpec(task=1, subject=0, start_direction=9))
    with pytest.raises(spec.UnknownNameError, match="controller"):
        run_episode(Press(), EpisodeSpec(task=1, subject=0, max_duration_s=0.1), controller="servo")


def test_the_b_mode_image_is_formed_only_for_policies_that_read_it():
    """A policy whose ``required_keys`` omit the ultrasound gets no image and none is formed (the labels and the
    plane quality need only the label pass); one that reads it gets it at the steps it is asked; a recorded
    episode keeps it at every step; forming it or not changes nothing in the episode."""
    from scenarios.policies.registry import make_policy

    class Frames:
        def __init__(self):
            self.frames = []

        def on_step(self, step):
            self.frames.append(step.frame)

    def imaged(frames):  # (step, formed) of the frames in skin contact (a black frame is formed at once)
        return [(k, f.formed) for k, f in enumerate(frames[:-1]) if f.coupled_frac > 0]

    def press(replan_steps, reads):
        policy = Press(dz=0.004)
        policy.replan_steps = replan_steps
        if reads:
            policy.required_keys = (spec.STATE, spec.FORCE, spec.ULTRASOUND)
        return policy

    episode = EpisodeSpec(**{**SHORT, "max_duration_s": 2.0})
    for policy in (press(1, reads=False), make_policy("hybrid")):
        seen = Frames()
        run_episode(policy, episode, controller="hybrid", subscribers=(seen,))
        assert imaged(seen.frames), "the probe never imaged"
        assert not any(formed for _, formed in imaged(seen.frames))
    results = {}
    for replan in (1, 3):  # asked at every step, then every third: the image is formed at those steps only
        reader, seen = press(replan, reads=True), Frames()
        results[replan] = run_episode(reader, episode, controller="hybrid", subscribers=(seen,))
        assert reader.seen and all(spec.ULTRASOUND in keys for keys in reader.seen)
        assert imaged(seen.frames) and all(formed == (k % replan == 0) for k, formed in imaged(seen.frames))
    recorded = run_episode(press(1, reads=False), episode, controller="hybrid", record=True)
    assert all(f[spec.ULTRASOUND].shape == (128, 128) for f in recorded.frames)
    plain = run_episode(press(1, reads=False), episode, controller="hybrid")
    same = lambda r: {k: v for k, v in r.metrics.items() if "latency" not in k and "wall" not in k}  # noqa: E731
    assert same(results[1]) == same(recorded) == same(plain)
    for key, series in plain.series.items():
        np.testing.assert_array_equal(series, results[1].series[key], err_msg=key)


def test_subscribers_see_the_episode():
    class Counter:
        def __init__(self):
            self.started, self.steps, self.ended = None, [], None

        def on_episode_start(self, episode, info):
            self.started = (episode.task, info["body_type"], info["controller"])

        def on_step(self, step):
            self.steps.append((step["step"], step["stage"], step["done"]))

        def on_episode_end(self, result):
            self.ended = result.stop_reason

    counter, silent = Counter(), object()  # a subscriber may define any subset of the hooks
    r = run_episode(Press(), EpisodeSpec(**{**SHORT, "max_duration_s": 1.0}), controller="hybrid",
                    subscribers=(counter, silent))
    assert counter.started == (1, "slim", "hybrid") and counter.ended == r.stop_reason == "time_limit"
    assert [s[0] for s in counter.steps] == list(range(len(r.series["t"]))) and counter.steps[-1][2]


def test_the_episodes_held_force_switch_sets_the_supervisors_governor():
    from controllers.held_force import HeldForceLimits
    from scenarios.runner.episode import _safety_limits
    from scenarios.runner.setup import EpisodeSetupError

    base = SafetyLimits(held=None)
    assert _safety_limits(base, EpisodeSpec(**SHORT)) is base  # None: as the limits say
    assert _safety_limits(None, EpisodeSpec(**SHORT)) == SafetyLimits()
    assert _safety_limits(base, EpisodeSpec(**SHORT, held_force=True)).held == HeldForceLimits()
    assert _safety_limits(SafetyLimits(held=HeldForceLimits()), EpisodeSpec(**SHORT, held_force=False)).held is None
    with pytest.raises(EpisodeSetupError, match="held_force 'on'.*True.*False"):
        run_episode(Press(), EpisodeSpec(**SHORT, held_force="on"), controller="position")  # before any world
