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
