"""Episodes as rerun recordings (.rrd): the scene in 3D (skin, organs, the arm from its URDF, the probe and its
path, the B-mode image in the probe's imaging plane, the standard plane's target), the cameras, the B-mode fan,
the F/T force and torque, set-point and band, stage and SAMM's alpha, each action chunk as a 3D path, and the
episode's events, on two time lines (``step`` at 15 Hz, ``sim_time`` in seconds).

* :class:`RerunRecorder` — a runner subscriber (``forceu run --rerun FILE.rrd``);
* ``record_sweep_episodes`` — the episodes where a comparison's arms disagree (``forceu compare --rerun N``);
* ``record_dataset_episode`` — an episode of a collected LeRobot dataset (``forceu dataset view``);
* ``summarize`` — the entities and rows of a recording, read back with rerun's reader;
* ``open_viewer`` — the native or web viewer (``forceu view FILE.rrd [--web]``).

Nothing here imports rerun until it is used, and twin/ and controllers/ never import it.
"""

from scenarios.lazy import lazy_exports

__getattr__, __all__ = lazy_exports(__name__, {
    "RerunRecorder": "recorder",
    "ChunkTap": "recorder",
    "RecordingError": "errors",
    "summarize": "readback",
    "record_dataset_episode": "dataset_view",
    "record_sweep_episodes": "sweep",
    "open_viewer": "viewer",
})
