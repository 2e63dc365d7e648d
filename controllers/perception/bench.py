"""Cost of the learned perception per frame on one core (``forceu bench --only segmentation``)."""

from __future__ import annotations

import time

import numpy as np


def time_segmentation(n: int = 100, warmup: int = 5, task_id: int = 2, subject_id: int = 12) -> dict:
    """Segment ``n`` rendered B-mode frames of a validation subject with one torch thread.

    Returns:
        dict with ``segment_cpu_median_ms`` (network forward + argmax, this thread's CPU time),
        ``quality_cpu_median_ms`` (the realistic scanner's whole ``visible_frac``: segmentation, atlas ROI,
        share), ``segment_wall_median_ms``, ``p90`` of the CPU times, ``threads`` (1), ``n``, ``parameters``.
    """
    import torch

    from controllers.perception.dataset import render_frames
    from controllers.perception.segmenter import ImageQuality, Segmenter
    from twin.anatomy import make_subject
    from twin.views import atlas_plane

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        segmenter = Segmenter()
        quality = ImageQuality(segmenter)
        bmode, _ = render_frames(subject_id, task_id, 16, seed=99)
        T_atlas = atlas_plane(task_id, make_subject(subject_id).body_type).T_torso_probe
        seg_cpu, seg_wall, q_cpu = [], [], []
        for k in range(n + warmup):
            img = bmode[k % len(bmode)]
            t0, c0 = time.perf_counter(), time.thread_time()
            segmenter.segment(img)
            c1, t1 = time.thread_time(), time.perf_counter()
            quality.visible_frac(img, task_id, T_atlas, T_atlas)
            c2 = time.thread_time()
            if k >= warmup:
                seg_cpu.append(c1 - c0)
                seg_wall.append(t1 - t0)
                q_cpu.append(c2 - c1)
    finally:
        torch.set_num_threads(threads)
    ms = lambda v, q=50: float(np.percentile(np.array(v) * 1e3, q))  # noqa: E731
    return {"segment_cpu_median_ms": ms(seg_cpu), "segment_cpu_p90_ms": ms(seg_cpu, 90),
            "quality_cpu_median_ms": ms(q_cpu), "segment_wall_median_ms": ms(seg_wall), "threads": 1, "n": int(n),
            "parameters": int(segmenter.config["parameters"])}


if __name__ == "__main__":
    import json

    print(json.dumps(time_segmentation(), indent=1))
