"""Perception a real classical scanner would have: a segmentation of the B-mode image and an estimated registration.

* ``classes`` — the segmented structures, the label-image → class mapping, Dice (numpy only);
* ``dataset`` — frames rendered at the poses scanners visit (B-mode + label image), for training and validation;
* ``model`` — the tiny U-Net (PyTorch, imported lazily: nothing here imports torch at module import);
* ``train`` — ``python -m controllers.perception.train``: the seeded, resumable training command;
* ``segmenter`` — the run-time segmentation and the image-only plane quality (``visible_frac``);
* ``shadow`` — how much of the segmented kidney section an acoustic shadow hides (numpy only);
* ``registration`` — the per-episode registration error model of the torso frame;
* ``bench`` — the cost per frame on one core (``forceu bench --only segmentation``).
"""
