"""Expert demonstrations as a LeRobotDataset (v3.0, or v2.1 for openpi): collect, write, check, describe.

See docs/dataset.md. The PyTorch loader over these files is ``vla.lerobot_loader.LeRobotFrames``.
"""

from scenarios.dataset.check import CheckReport, check_dataset
from scenarios.dataset.collect import CollectConfig, CollectSummary, collect
from scenarios.dataset.describe import describe
from scenarios.dataset.errors import DatasetError, FrameError, PlanError, SourceError
from scenarios.dataset.features import Feature, frame_features
from scenarios.dataset.plan import PlanEntry, make_plan, parse_index_list
from scenarios.dataset.sources import SourceEpisode, resolve_source

__all__ = [
    "CheckReport", "CollectConfig", "CollectSummary", "DatasetError", "Feature", "FrameError", "PlanEntry",
    "PlanError", "SourceEpisode", "SourceError", "check_dataset", "collect", "describe", "frame_features",
    "make_plan", "parse_index_list", "resolve_source",
]
