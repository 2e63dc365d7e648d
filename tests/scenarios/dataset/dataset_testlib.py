"""Helpers of the dataset tests (a module of its own name: test files import it, never ``conftest``)."""


class Spy:
    """A labeller mixin (``class SpyLabeller(Spy, MarkovLabeller)``): remembers each observation it labelled and
    its label, in order, as ``seen``."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.seen = []

    def label(self, obs):
        chunk = super().label(obs)
        self.seen.append((obs, chunk))
        return chunk


def fake_selection_runs(monkeypatch, outcome, code: str = "abc1234"):
    """scenarios.dataset.selection with each episode replaced by ``outcome(policy name, episode index)``: returns
    the calls, a list of (policy, index), whose ``fail_after`` (raise KeyboardInterrupt after that many calls: a
    killed run) and ``code`` (the checkout's git describe) a test can set."""
    from scenarios.dataset import selection

    class Calls(list):
        fail_after = None

    calls = Calls()
    calls.code = code

    def fake(job):
        policy, n, layout, subjects, index = job
        if calls.fail_after is not None and len(calls) >= calls.fail_after:
            raise KeyboardInterrupt
        calls.append((policy, index))
        return {"index": index, "success": outcome(policy, index), "controller": "position",
                "force_in_band_frac": 0.95, "force_peak_n": 9.0, "duration_s": 12.0, "stop_reason": ""}

    monkeypatch.setattr(selection, "_job", fake)
    monkeypatch.setattr(selection, "code_version", lambda root=None: calls.code)
    return calls
