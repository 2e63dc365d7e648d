"""scripts/task5_validation_pair.py picks the stratified layout's task-5 episodes: the first ``n``, or ``n`` after the
first ``skip`` (fresh episodes for a choice made on the earlier ones), with their layout indices."""

import sys
from pathlib import Path

import pytest

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


@pytest.fixture
def task5_episodes(monkeypatch, load_script):
    monkeypatch.syspath_prepend(str(SCRIPTS))  # its sibling result_lines
    yield load_script("task5_validation_pair").task5_episodes
    sys.modules.pop("result_lines", None)


def test_skip_continues_the_layout_where_the_first_episodes_end(task5_episodes):
    first, fresh, both = task5_episodes(5), task5_episodes(4, skip=5), task5_episodes(9)
    assert [i for i, _ in first] == [0, 3, 6, 9, 12]
    assert [i for i, _ in fresh] == [15, 18, 21, 24]
    assert [(i, s.seed, s.subject) for i, s in first + fresh] == [(i, s.seed, s.subject) for i, s in both]
    assert all(s.task == 5 for _, s in fresh)


@pytest.mark.parametrize("n, skip", [(-1, 0), (3, -2)])
def test_a_negative_count_is_refused(task5_episodes, n, skip):
    with pytest.raises(ValueError, match="must be >= 0"):
        task5_episodes(n, skip=skip)
