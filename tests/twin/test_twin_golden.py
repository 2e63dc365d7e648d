"""Golden trajectories: the twin's ticks and whole episodes must stay bit-identical across speed work.

The golden data (``tests/twin/data/golden_tick.npz``, ``tests/twin/data/golden_episodes.json``) was recorded from
the code before the tick and reset optimisations of issue 13. A failure here means a change altered the physics,
the sensor, a controller or the episode's numbers, not merely its speed: find the cause rather than re-record.
Re-recording (``python tests/twin/test_twin_golden.py --write``) is for deliberate behaviour changes only, and the
commit must say why.

What is compared:

* the tick sequence (:func:`tick_sequence`): a real subject with breathing and a lying position, the probe above
  the skin, an admittance approach and slide through the ruckig smoother (free space, contact, friction), a
  patient shift, then the hybrid controller, then a second reset onto a bare obese subject under position
  control; per tick the joints, joint speeds, FT reading, contact force and point, the Pinocchio tip pose and
  PyBullet's tip pose — all compared exactly (a SHA-256 over every tick, and the arrays of every 10th tick so a
  failure can say how far apart they are);
* the metrics of whole episodes (``forceu run --json``), everything but the wall-clock figures.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

if __name__ == "__main__":  # re-recording: the CPU kernels the tests ask for, set before numpy loads
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import conftest  # noqa: F401  (tests/conftest.py sets the AVX2 kernel variables on x86-64)

    sys.path[0] = str(Path(__file__).resolve().parents[2])  # tests/ out, the repository first: tests/scenarios
    # and tests/twin (no packages) would otherwise shadow the scenarios and twin packages

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"
TICK_FILE = DATA / "golden_tick.npz"
EPISODE_FILE = DATA / "golden_episodes.json"
WALL_CLOCK_KEYS = ("wall_s", "policy_latency_ms")  # timings: never part of the comparison
# (policy, task, subject, seed): the episode the test runs; the file holds more for the before/after report
TESTED_EPISODE = ("admittance", 2, 11, 5)
RECORDED_EPISODES = (("hybrid", 1, 12, 3), TESTED_EPISODE, ("hybrid", 4, 3, 7))
COLUMNS = ("t", "q", "qd", "wrench", "contact", "T_pin", "T_pb")


def _row(world) -> dict[str, np.ndarray]:
    state = world.robot_state()
    c = world.contact
    contact = np.array([float(c.in_contact), c.indentation_m, c.normal_force_n, *c.force, *c.point, *c.normal])
    return {"t": np.array([state.t_s]), "q": state.q, "qd": state.qd, "wrench": state.wrench, "contact": contact,
            "T_pin": state.T_base_probe.ravel(), "T_pb": world.link_pose("probe_tip").ravel()}


def _drive(world, controller, smoother, ticks: int, rows: list, shift_m: float = 0.0) -> None:
    for k in range(ticks):
        ref = smoother.step()
        cmd, _ = controller.compute(world.robot_state(), ref)
        world.command(q=cmd.q, qd=cmd.qd)
        if shift_m and 450 <= k < 500:
            world.shift_patient(shift_m / 50)
        world.step(1)
        rows.append(_row(world))


def tick_sequence() -> dict[str, np.ndarray]:
    """Run the fixed tick sequence on a fresh world: one (ticks, …) array per column of :data:`COLUMNS`, and
    ``cameras``, the wrist and side images (24×32) in contact."""
    from controllers import make_controller
    from controllers.smoothing import ChunkSmoother
    from twin.anatomy import make_subject
    from twin.body import skin_pose
    from twin.contact import bare_subject
    from twin.spec import chunk_waypoints
    from twin.world import ScannerWorld

    world = ScannerWorld()
    rows: list = []
    try:
        world.reset(seed=7, subject=make_subject(3), lying_position="higher", breathing="normal")
        T_above = skin_pose(world.subject.shape, 0.02, 0.1)
        T_above[:3, 3] -= 0.007 * T_above[:3, 2]
        world.place_probe(T_above, 0.0, settle_ticks=40)  # 12 mm above: the approach skips contact checks
        rows.append(_row(world))
        smoother = ChunkSmoother()
        for name, ticks, shift in (("admittance", 700, 0.004), ("hybrid", 300, 0.0)):
            state = world.robot_state()
            controller = make_controller(name, world.kin)
            controller.reset(state)
            smoother.reset(state.T_base_probe, state.t_s)
            actions = np.zeros((10, 6))
            actions[:, 0], actions[:, 5] = 0.0008, 0.002  # slide along the probe's x, turn about its axis
            smoother.set_chunk(chunk_waypoints(state.T_base_probe, actions), state.t_s, np.full(10, 5.0))
            _drive(world, controller, smoother, ticks, rows, shift)
        cameras = np.stack([world.render_camera(name, (24, 32)) for name in ("wrist", "side")])
        world.reset(seed=2, subject=bare_subject("obese"), breathing="deep")
        world.place_probe(skin_pose(world.subject.shape, -0.04, -0.2), 4.0, settle_ticks=30)
        q_goal = world.q.copy()
        for _ in range(150):
            q_goal = q_goal + np.array([0, 2e-5, -2e-5, 0, 0, 1e-5])
            world.command(q=q_goal)
            world.step()
            rows.append(_row(world))
    finally:
        world.close()
    return {"cameras": cameras, **{k: np.array([r[k] for r in rows]) for k in COLUMNS}}


def digest(arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of the arrays' exact bytes, in :data:`COLUMNS` order."""
    h = hashlib.sha256()
    for k in COLUMNS:
        h.update(np.ascontiguousarray(arrays[k], dtype=np.float64).tobytes())
    return h.hexdigest()


def episode_metrics(policy: str, task: int, subject: int, seed: int) -> dict:
    """``forceu run --json`` metrics of one episode, without the wall-clock figures."""
    import contextlib
    import io

    from scenarios.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["run", "--policy", policy, "--task", str(task), "--subject", str(subject), "--seed", str(seed),
                     "--json"])
    assert code == 0, out.getvalue()
    record = json.loads(out.getvalue().strip().splitlines()[-1])
    return {k: v for k, v in record.items() if k not in WALL_CLOCK_KEYS}


def test_tick_sequence_is_bit_identical_to_the_golden():
    golden = np.load(TICK_FILE)
    now = tick_sequence()
    for k in COLUMNS:  # the sampled rows first: a failure then says which quantity and by how much
        sampled = now[k][::10]
        assert sampled.shape == golden[k].shape, k
        diff = float(np.max(np.abs(sampled - golden[k])))
        assert np.array_equal(sampled, golden[k]), f"{k} differs from the golden by up to {diff:.3g}"
    assert digest(now) == str(golden["digest"]), "a tick between the sampled ones differs from the golden"
    assert np.array_equal(now["cameras"], golden["cameras"]), "the camera images differ from the golden"


def test_tick_sequence_exercises_free_space_contact_and_both_resets():
    golden = np.load(TICK_FILE)
    in_contact = golden["contact"][:, 0]
    assert 0 < in_contact.mean() < 1  # both free space and contact
    assert golden["contact"][:, 2].max() > 3.0  # the approach reached the force target
    assert np.all(np.diff(golden["t"][:, 0]) != 0)  # time advances (and restarts at the second reset)


@pytest.mark.parametrize("episode", [TESTED_EPISODE], ids=lambda e: "-".join(map(str, e)))
def test_episode_metrics_equal_the_golden(episode):
    golden = json.loads(EPISODE_FILE.read_text())["-".join(map(str, episode))]
    now = episode_metrics(*episode)
    # every metric recorded then is bit-identical now; metrics added since (breaches, privileges) sit beside them
    assert {k: now.get(k) for k in golden} == golden


def write() -> None:
    """Record the golden files from the current code."""
    DATA.mkdir(exist_ok=True)
    arrays = tick_sequence()
    np.savez_compressed(TICK_FILE, digest=np.array(digest(arrays)), cameras=arrays["cameras"],
                        **{k: arrays[k][::10] for k in COLUMNS})
    episodes = {"-".join(map(str, e)): episode_metrics(*e) for e in RECORDED_EPISODES}
    EPISODE_FILE.write_text(json.dumps(episodes, indent=1, sort_keys=True) + "\n")
    print(f"wrote {TICK_FILE} ({len(arrays['t'])} ticks, {digest(arrays)[:12]}) and {EPISODE_FILE}")


if __name__ == "__main__":
    if "--write" not in sys.argv:
        sys.exit("usage: python tests/twin/test_twin_golden.py --write   (re-records the golden files)")
    write()
