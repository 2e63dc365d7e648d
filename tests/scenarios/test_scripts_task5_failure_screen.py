"""scripts/task5_failure_screen.py's summary of a pair's still views: where the learned survey stops on an over-counted,
part-shadowed atlas window, and where the search's first moves climb to a shadowed view; its id lists."""

import pytest


@pytest.fixture
def screen(load_script):
    return load_script("task5_failure_screen")


def _view(dy_mm, vis, score, share=None, ok=None, off_mm=2.0, ang_deg=3.0, own=None):
    return {"dy_mm": dy_mm, "vis": vis, "ok": vis >= 0.6 if ok is None else ok, "off_mm": off_mm, "ang_deg": ang_deg,
            "share": score if share is None else share, "score": score, "own": score if own is None else own}


def test_an_over_counted_shadowed_window_that_ends_the_survey(screen):
    views = [_view(-3.0, 0.45, 0.93), _view(0.0, 0.7, 0.9), _view(3.0, 0.3, 0.4, off_mm=9.0)]
    neighbours = [_view(-3.0, 0.4, 0.97), _view(-3.0, 0.65, 0.92), _view(-3.0, 0.9, 0.99, ok=False, ang_deg=11.0)]
    s = screen.summary(views, neighbours, located=True)
    assert s["stops"] and s["start_dy_mm"] == -3.0 and not s["start_ok"] and s["window_ok"]
    assert s["over"] == 2  # the start view and its shadowed neighbour; the 3 mm view lies off the plane
    assert s["plateau_bad"] == 1  # 0.9 is within 0.05 of 0.93 and acceptable: not counted
    assert s["climbs_bad"] == 2 and s["climbs_shadowed"] == 1  # the tilted one is bad but not shadowed


def test_a_window_that_does_not_end_the_survey(screen):
    views = [_view(0.0, 0.9, 0.78), _view(3.0, 0.8, 0.7)]
    assert not screen.summary(views, [], located=True)["stops"]  # under LEARNED_GOOD_WINDOW 0.8
    views = [_view(0.0, 0.9, 0.95)]
    assert not screen.summary(views, [], located=False)["stops"]  # no hilum located: the next window is swept
    s = screen.summary([_view(0.0, 0.9, 0.95, own=0.7)], [], located=True)
    assert s["stops"] and s["start_ok"] and not s["own_stop"] and s["over"] == 0


def test_id_lists(screen):
    assert screen.parse_ids("549-551,560") == [549, 550, 551, 560]
