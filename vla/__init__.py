"""ForceU-VLA and its baselines (pi0, pi0.5, ForceVLA and the paper's ablations) in PyTorch.

Small re-implementations of the architectures, trained from scratch; not the released weights. Importing
``vla`` is light (no torch); the modules that need torch import it themselves:

* ``vla.config``      frozen presets (``get_config``, ``config_names``)            -- no torch
* ``vla.model``       the model (encoders, VLM trunk, FUSFM, SAMM, MoE, flow-matching action expert)
* ``vla.train``       training loop with checkpoints and exact resume
* ``vla.policy``      ``VLAPolicy.from_checkpoint(path)``: the twin Policy
* ``vla.checkpoint``  checkpoint files and ``CheckpointError``
* ``vla.synthetic``   a synthetic dataset with learnable structure
* ``vla.normalize``   ``compute_stats`` and the normaliser
* ``vla.bench``       ``time_inference``
"""
