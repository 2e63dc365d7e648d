"""Frozen model configs and the preset registry (ForceU-VLA and its baselines).

A preset is a base architecture (``pi0``: state token + action/time MLP; ``pi0.5``: state discretised into the
prompt + adaRMS time conditioning) plus the modules the paper's ablations switch on one by one:

=================  ==========  ==================  =====  ==========
preset             base        ultrasound          SAMM   force MoE
=================  ==========  ==================  =====  ==========
``pi0``            pi0         --                  --     --
``pi0+us``         pi0         prefix tokens       --     --
``pi0+us+f``       pi0         FUSFM (with force)  --     --
``pi0+us+f+s``     pi0         FUSFM (with force)  yes    --
``pi0.5``          pi0.5       --                  --     --
``pi0.5+us``       pi0.5       prefix tokens       --     --
``pi0.5+us+f``     pi0.5       FUSFM (with force)  --     --
``forceu-vla``     pi0.5       FUSFM (with force)  yes    --
``forcevla``       pi0         --                  --     yes
=================  ==========  ==================  =====  ==========

Every preset has two sizes: ``default`` (sized for one CPU core at inference) and ``tiny`` (tests). Ask for
``get_config("pi0", size="tiny")`` or, equivalently, ``get_config("pi0-tiny")``. No torch import here.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from typing import Any

from twin.errors import UnknownNameError
from twin.spec import ACTION_DIM, DEFAULT_CAMERA_SIZE, DEFAULT_US_SIZE, FORCE_DIM, STATE_DIM
from twin.tasks import TASKS


def _default_vocab_words() -> tuple[str, ...]:
    """The fixed word vocabulary: every word of the five task instructions plus common scanning words."""
    extra = ("a", "and", "at", "scan", "probe", "move", "press", "hold", "contact", "skin", "image", "plane",
             "standard", "up", "down", "to", "of", "in", "on", "abdomen", "patient", "find", "center", "slowly")
    words = {w for task in TASKS.values() for w in re.findall(r"[a-z0-9]+", task.instruction.lower())}
    return tuple(sorted(words | set(extra)))


VIEW_DIM = 6  # len(vla.view_input.VIEW_INPUTS) (that module imports the perception; a test keeps them equal)
BASES = ("pi0", "pi0.5")
ULTRASOUND_MODES = ("none", "prefix", "fusfm")
SIZES = ("default", "tiny")


@dataclass(frozen=True)
class VLAConfig:
    """Everything needed to rebuild a model; stored as JSON in each checkpoint.

    Widths are feature sizes, ``*_depth`` transformer layers. All images are square-patched ViTs (the SigLIP
    and USFM roles); an ``*_backbone`` path swaps the built-in module for a ``transformers`` model on disk.
    """

    name: str = "forceu-vla"
    size: str = "default"
    base: str = "pi0.5"  # "pi0": state token + action/time MLP; "pi0.5": state in the prompt + adaRMS
    ultrasound: str = "fusfm"  # "none" | "prefix" (US tokens join the VLM prefix) | "fusfm" (US + force via FUSFM)
    samm: bool = True  # stage-adaptive alpha(F); without it alpha == 1 (FUSFM added at full strength)
    force_moe: bool = False  # ForceVLA: force token + top-1 MoE over [prefix; force token]

    # how the checkpoint is run (docs/design.md, "Learning in the twin": the controller is part of the policy)
    controller: str = "position"  # the paper's VLAs command motion on position control
    force_targets: bool = False  # no per-step force targets are predicted (the force loop is in the increments)
    replan_steps: int = 2  # ask for a new chunk after this many executed steps (closed-loop force regulation)
    # training recipe (docs/vla.md "Recipe"): actions z-scored with the statistics of their stage (off the skin /
    # on it, told apart by the observed probe-axis force), so the sub-millimetre corrections in contact count
    stage_norm: bool = False
    frozen_encoders: bool = False  # camera and ultrasound ViTs pretrained (vla.pretrain) and frozen
    # a deviation from the paper (issue 11's "short history"): the B-mode frame of the previous chunk request
    # (replan_steps policy steps earlier) is encoded too and joins the current frame's tokens, marked by a learned
    # embedding, so that the breathing's phase and direction can be seen (one frame shows neither)
    us_history: bool = False
    # policy steps between the current frame and the history frame (0: replan_steps, the previous request's); a
    # multiple of replan_steps. The breath moves the kidney by at most about 0.9 mm in 2 steps (7.5 mm peak to peak
    # at 0.29 Hz, twin.breathing), about a pixel of the 128-row image, and by up to 3.5 mm in 8 steps
    us_history_gap: int = 0
    # a deviation from the paper (issue 32): six view numbers (vla.view_input.VIEW_INPUTS: the learned view score,
    # its drop below the episode's best, the located target) computed per chunk from the policy's own B-mode frames
    # with the shipped segmenter, in the estimated registration, enter through a zero-initialised projection added
    # to every action-expert token (so a model started from one without it answers as that model did)
    view_input: bool = False

    # action chunk: H probe-frame increments at 15 Hz (twin.spec action convention)
    horizon: int = 10
    action_dim: int = ACTION_DIM
    state_dim: int = STATE_DIM
    force_dim: int = FORCE_DIM
    camera_size: tuple[int, int] = DEFAULT_CAMERA_SIZE  # (height, width) of wrist and side RGB
    us_size: tuple[int, int] = DEFAULT_US_SIZE  # (depth rows, scan lines) of the B-mode image

    # VLM trunk over [F_l; F_w; F_s] (also the width of every encoder's output tokens)
    width: int = 128
    depth: int = 2  # 2 x 128 rather than 3 x 96: same training cost, ~10 % faster chunks (overhead-bound on CPU)
    heads: int = 4
    mlp_ratio: int = 3
    # action expert: one layer per VLM layer, attending to that layer's prefix keys/values (pi0's layout)
    expert_width: int = 128
    expert_mlp_ratio: int = 3
    # image encoders (SigLIP role: one ViT shared by wrist and side; USFM role: its own ViT)
    patch: int = 16  # 96 px / 16 -> 6 x 6 = 36 tokens per camera
    vision_depth: int = 1
    us_patch: int = 16  # 128 px / 16 -> 8 x 8 = 64 tokens
    us_depth: int = 1
    # language: word tokenizer with a fixed vocabulary, unseen words hashed into buckets
    max_prompt_tokens: int = 16
    vocab_words: tuple[str, ...] = field(default_factory=_default_vocab_words)
    hash_buckets: int = 128
    state_bins: int = 256  # pi0.5: each normalised state dim clipped to [-state_clip, state_clip], binned
    state_clip: float = 3.0

    # FUSFM / SAMM (paper, Method): tau init 5 N, gamma init 2, alpha in [0.1, 1], lambda = 0.1
    fusion_heads: int = 4
    fusion_mlp_ratio: int = 2
    tau_init_n: float = 5.0
    gamma_init_n: float = 2.0
    alpha_low: float = 0.1
    alpha_high: float = 1.0
    stage_loss_weight: float = 0.1
    # ForceVLA MoE
    moe_experts: int = 4
    moe_top_k: int = 1

    # flow matching (openpi: t = 1 is noise, 10 Euler steps)
    num_steps: int = 10
    time_min_period: float = 4e-3
    time_max_period: float = 4.0

    # optional pretrained backbones from local folders (transformers format); None = built-in small modules
    vision_backbone: str | None = None  # e.g. a SigLIP vision tower
    us_backbone: str | None = None  # e.g. a ViT holding USFM weights
    vlm_backbone: str | None = None  # e.g. PaliGemma's / Gemma's language model (hidden states per layer)

    def __post_init__(self):
        # frozen dataclass + JSON round trip: lists come back from JSON, store tuples
        for key in ("camera_size", "us_size", "vocab_words"):
            object.__setattr__(self, key, tuple(getattr(self, key)))
        problems = []
        if self.base not in BASES:
            problems.append(f"base {self.base!r} not in {BASES}")
        if self.ultrasound not in ULTRASOUND_MODES:
            problems.append(f"ultrasound {self.ultrasound!r} not in {ULTRASOUND_MODES}")
        if self.size not in SIZES:
            problems.append(f"size {self.size!r} not in {SIZES}")
        if self.us_history and self.ultrasound == "none":
            problems.append("us_history=True needs an ultrasound input (ultrasound='prefix' or 'fusfm')")
        if not isinstance(self.us_history_gap, int) or isinstance(self.us_history_gap, bool) \
                or self.us_history_gap < 0:
            problems.append(f"us_history_gap={self.us_history_gap!r} is not a whole number of steps >= 0")
        elif self.us_history_gap and not self.us_history:
            problems.append(f"us_history_gap={self.us_history_gap} needs us_history=True")
        elif self.us_history_gap % max(self.replan_steps, 1):
            problems.append(f"us_history_gap={self.us_history_gap} is not a multiple of replan_steps="
                            f"{self.replan_steps} (the history frame must be one the policy was asked with)")
        if not isinstance(self.view_input, bool):
            problems.append(f"view_input={self.view_input!r} is not a bool")
        if self.samm and self.ultrasound != "fusfm":
            problems.append("samm=True needs ultrasound='fusfm' (SAMM scales the FUSFM features)")
        if self.force_moe and self.ultrasound == "fusfm":
            problems.append("force_moe and FUSFM are alternative force fusions; pick one")
        for key in ("width", "expert_width"):
            if getattr(self, key) % self.heads:
                problems.append(f"{key}={getattr(self, key)} is not divisible by heads={self.heads}")
        if self.width % self.fusion_heads:
            problems.append(f"width={self.width} is not divisible by fusion_heads={self.fusion_heads}")
        for key, size, patch in (("camera_size", self.camera_size, self.patch), ("us_size", self.us_size,
                                                                                 self.us_patch)):
            if len(size) != 2 or size[0] % patch or size[1] % patch:
                problems.append(f"{key}={size} is not a multiple of the patch size {patch}")
        if self.controller not in ("position", "hybrid", "admittance"):
            problems.append(f"controller {self.controller!r} not in ('position', 'hybrid', 'admittance')")
        if not 1 <= self.replan_steps <= self.horizon:
            problems.append(f"replan_steps={self.replan_steps} must lie in 1..horizon={self.horizon}")
        if self.horizon < 1 or self.num_steps < 1:
            problems.append("horizon and num_steps must be >= 1")
        if self.uses_last_prefix_tokens and self.prefix_len < self.horizon:
            problems.append(f"prefix has {self.prefix_len} tokens, fewer than horizon={self.horizon}: the "
                            "fused features are read from the last H prefix tokens")
        if self.moe_top_k != 1:
            problems.append("only top-1 routing is implemented (ForceVLA)")
        if self.gamma_init_n <= 0 or self.tau_init_n <= 0:
            problems.append("tau_init_n and gamma_init_n must be > 0 [N]")
        if problems:
            raise ValueError("invalid VLAConfig: " + "; ".join(problems))

    # ----- derived sizes (no state of their own) -----
    @property
    def camera_tokens(self) -> int:
        """Tokens per RGB camera from the built-in ViT."""
        return (self.camera_size[0] // self.patch) * (self.camera_size[1] // self.patch)

    @property
    def us_tokens(self) -> int:
        """Tokens of the ultrasound image from the built-in ViT."""
        return (self.us_size[0] // self.us_patch) * (self.us_size[1] // self.us_patch)

    @property
    def prompt_len(self) -> int:
        """Language tokens: BOS + words (+ a state marker and one token per state dim for pi0.5)."""
        return self.max_prompt_tokens + (1 + self.state_dim if self.base == "pi0.5" else 0)

    @property
    def prefix_len(self) -> int:
        """Tokens of the VLM prefix [F_l; F_w; F_s (; F_u (; F_u of the previous frame))] for the built-in
        encoders."""
        us = self.us_tokens * (2 if self.us_history else 1) if self.ultrasound == "prefix" else 0
        return self.prompt_len + 2 * self.camera_tokens + us

    @property
    def history_steps(self) -> int:
        """Policy steps from the history frame to the current one (``us_history``; 0 without it)."""
        return (self.us_history_gap or self.replan_steps) if self.us_history else 0

    @property
    def view_dim(self) -> int:
        """Width of the view input (``view_input``: ``len(vla.view_input.VIEW_INPUTS)``; 0 without it)."""
        return VIEW_DIM if self.view_input else 0

    @property
    def uses_last_prefix_tokens(self) -> bool:
        """FUSFM and the ForceVLA MoE add their last H output tokens to the action-expert tokens."""
        return self.ultrasound == "fusfm" or self.force_moe

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples become lists)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> VLAConfig:
        """Rebuild from :meth:`to_dict`; raises ValueError naming unknown or invalid fields."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown VLAConfig fields {unknown}; valid: {sorted(known)}")
        return cls(**data)


# name -> fields that differ from the VLAConfig defaults (which are ForceU-VLA's)
_PRESETS: dict[str, dict[str, Any]] = {
    "forceu-vla": dict(base="pi0.5", ultrasound="fusfm", samm=True),
    "pi0": dict(base="pi0", ultrasound="none", samm=False),
    "pi0+us": dict(base="pi0", ultrasound="prefix", samm=False),
    "pi0+us+f": dict(base="pi0", ultrasound="fusfm", samm=False),
    "pi0+us+f+s": dict(base="pi0", ultrasound="fusfm", samm=True),
    "pi0.5": dict(base="pi0.5", ultrasound="none", samm=False),
    "pi0.5+us": dict(base="pi0.5", ultrasound="prefix", samm=False),
    "pi0.5+us+f": dict(base="pi0.5", ultrasound="fusfm", samm=False),
    "forcevla": dict(base="pi0", ultrasound="none", samm=False, force_moe=True),
}
# the tiny size keeps the architecture (every module present) and shrinks every width and depth
_TINY = dict(width=32, depth=1, heads=2, mlp_ratio=2, expert_width=32, expert_mlp_ratio=2, patch=16,
             vision_depth=1, us_patch=32, us_depth=1, max_prompt_tokens=12, hash_buckets=32, fusion_heads=2,
             fusion_mlp_ratio=2)
_SIZES: dict[str, dict[str, Any]] = {"default": {}, "tiny": _TINY}
# what every preset built by get_config uses (a checkpoint's config.json keeps what it was trained with)
_RECIPE = dict(stage_norm=True)

PRESET_NAMES: tuple[str, ...] = tuple(_PRESETS)


def config_names() -> list[str]:
    """Every accepted config name: each preset, and each preset with a ``-tiny`` suffix."""
    return [*PRESET_NAMES, *(f"{n}-tiny" for n in PRESET_NAMES)]


def get_config(name: str, size: str | None = None, **overrides: Any) -> VLAConfig:
    """Return the frozen config of a preset.

    Args:
        name: a preset name (``pi0``, ``forceu-vla``, ...), optionally with a ``-tiny`` suffix.
        size: ``"default"`` or ``"tiny"``; a ``-tiny`` suffix on ``name`` means ``size="tiny"``.
        **overrides: VLAConfig fields to change (e.g. ``horizon=16``).

    Raises:
        UnknownNameError: ``name`` or ``size`` is not valid (the message lists the valid ones).
        ValueError: an override is not a field or makes the config inconsistent.
    """
    base_name = str(name).strip()
    if base_name.endswith("-tiny") and base_name[:-5] in _PRESETS:
        if size not in (None, "tiny"):
            raise ValueError(f"config {name!r} is tiny but size={size!r} was asked for")
        base_name, size = base_name[:-5], "tiny"
    if base_name not in _PRESETS:
        raise UnknownNameError("VLA preset", name, config_names())
    size = size or "default"
    if size not in _SIZES:
        raise UnknownNameError("VLA preset size", size, list(_SIZES))
    known = {f.name for f in dataclasses.fields(VLAConfig)}
    bad = sorted(set(overrides) - known)
    if bad:
        raise ValueError(f"unknown VLAConfig fields {bad}; valid: {sorted(known)}")
    return VLAConfig(name=base_name, size=size, **{**_RECIPE, **_PRESETS[base_name], **_SIZES[size], **overrides})
