"""The retry arm's pairing: the retry episode runs only where the plain one lasted the stall time, pairs resume, and
another run's file is refused."""

import json

import pytest

from scenarios.dataset import retry_pairing
from scenarios.dataset.selection import SelectionError


@pytest.fixture
def fake_episodes(monkeypatch):
    """Episodes by index: plain lasts 5 s (solved) or 90 s (failed); the retry arm solves every long one."""
    runs = []

    def record(policy, episode):
        runs.append((policy, episode))
        long = episode % 2 == 1
        retry = "retry=" in policy
        return {"success": (not long) or retry, "duration_s": 90.0 if long and not retry else 5.0 + episode,
                "force_peak_n": 6.0, "force_in_band_frac": 1.0}

    monkeypatch.setattr(retry_pairing, "episode_record", record)
    monkeypatch.setattr("scenarios.dataset.validation.validation_episodes", lambda n, layout, subjects: list(range(n)))
    return runs


def test_only_long_plain_episodes_run_the_retry_arm_and_the_table_pairs_them(tmp_path, fake_episodes):
    summary = retry_pairing.retry_paired("vla:x", 20.0, [0, 1, 2, 3], tmp_path, episodes=10)
    assert [p for p, _ in fake_episodes] == ["vla:x", "vla:x", "vla:x?retry=20", "vla:x", "vla:x",
                                            "vla:x?retry=20"]
    assert summary["paired"] == 4 and summary["episodes"] == 10 and summary["retry_episodes_run"] == 2 and summary["gains"] == 2 and summary["losses"] == 0
    assert summary["candidate_successes"] == 4 and summary["previous_successes"] == 2 and "ship" not in summary
    fake_episodes.clear()
    again = retry_pairing.retry_paired("vla:x", 20.0, [0, 1, 2, 3], tmp_path, episodes=10)
    assert fake_episodes == [] and again["gains"] == 2  # resumed: nothing ran twice


def test_a_given_plain_record_is_used_and_another_run_s_file_refused(tmp_path, fake_episodes):
    plain = {0: {"success": False, "duration_s": 19.9, "force_peak_n": 5.0, "force_in_band_frac": 1.0}}
    summary = retry_pairing.retry_paired("vla:x", 20.0, [0], tmp_path, episodes=10, plain_records=plain)
    assert fake_episodes == [] and summary["candidate_successes"] == 0  # 19.9 s < 20 s: the same episode
    with pytest.raises(SelectionError, match="another run"):
        retry_pairing.retry_paired("vla:x", 30.0, [0], tmp_path, episodes=10)
    with pytest.raises(SelectionError, match="indices"):
        retry_pairing.retry_paired("vla:x", 20.0, [10], tmp_path / "b", episodes=10)
    assert json.loads((tmp_path / "pairs.jsonl").read_text().splitlines()[0])["stall_s"] == 20.0


def test_the_retry_name_adds_to_an_existing_query():
    assert retry_pairing.retry_name("vla:p", 20.0) == "vla:p?retry=20"
    assert retry_pairing.retry_name("vla:p?noise_scale=0.5", 12.5) == "vla:p?noise_scale=0.5&retry=12.5"
