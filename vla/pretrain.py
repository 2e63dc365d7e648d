"""Frozen encoders in the roles of the paper's pretrained SigLIP and USFM, and their cached tokens.

The paper's image encoders are pretrained and kept (nearly) frozen; none of those weights can be had here, so
the camera ViT (SigLIP role, shared by wrist and side) and the ultrasound ViT (USFM role) are pretrained once on
the twin's own images of the training subjects, then frozen, and their output tokens are computed once per frame
and cached (``vla.token_cache``). A training step then costs only trunk + fusion + action expert.

**Pretraining objective** (training time only; nothing of it reaches a policy at run time). From each
encoder's tokens, through an attention-pooling head that is thrown away afterwards, predict privileged facts of
the frame that the images show:

* the probe's pose in the frame of the task's true standard plane, ``log(T_base_goal⁻¹ · T_base_probe)``
  (6 numbers, z-scored) — where the probe is relative to the view it looks for;
* whether the probe is on the skin.

The camera head sees the wrist and side tokens (it must read the patient's placement and the probe's position
from the pictures); the ultrasound head sees the B-mode tokens and is scored on frames in contact only (off the
skin the image is empty). ``T_base_goal`` comes from the episode's metadata (subject, task, lying position)
through the twin's anatomy; it is never an input.

Files: ``encoders.safetensors`` (the two ViTs' weights, loadable into any preset of the same size) and
``encoders.json`` (config fields they depend on, objective, losses, timings).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from twin.errors import ForceuError
from vla.config import VLAConfig

ENCODERS_FILE = "encoders.safetensors"
ENCODERS_META = "encoders.json"
# config fields the encoders' shapes depend on: a preset can load them only if these agree
ENCODER_FIELDS = ("width", "heads", "mlp_ratio", "patch", "vision_depth", "us_patch", "us_depth", "camera_size",
                  "us_size")


class PretrainError(ForceuError, ValueError):
    """Encoders that do not fit a config, or data that cannot be pretrained on; the message names the problem."""


# ---------------------------------------------------------------------------------------------- frames in memory
@dataclass
class FrameStore:
    """Every frame of one or more datasets, decoded once: images, numeric columns, chunks, per-frame targets.

    Attributes:
        wrist, side: uint8 (n, Hc, Wc, 3); ultrasound: uint8 (n, Hu, Wu).
        state (n, 12), force (n, 6), actions (n, H, 6), action_is_pad (n, H), stage (n,), prompts: list of n str.
        goal_pose: (n, 6) probe pose in the true plane's frame (privileged pretraining target).
        episode: (n,) global episode index; subjects: (n,) subject id of the frame.
    """

    wrist: np.ndarray
    side: np.ndarray
    ultrasound: np.ndarray
    state: np.ndarray
    force: np.ndarray
    actions: np.ndarray
    action_is_pad: np.ndarray
    stage: np.ndarray
    prompts: list[str]
    goal_pose: np.ndarray
    episode: np.ndarray
    subjects: np.ndarray

    def __len__(self) -> int:
        return len(self.state)


def _episode_meta(root: Path) -> list[dict[str, Any]]:
    """Per-episode subject, task and lying position of a v3.0 or v2.1 dataset, in episode order."""
    import pyarrow.parquet as pq

    info = json.loads((root / "meta/info.json").read_text())
    if info.get("codebase_version") == "v3.0":
        rows = []
        for path in sorted((root / "meta/episodes").glob("*/*.parquet")):
            rows += pq.read_table(path, columns=["episode_index", "subject", "task_id", "lying_position"]).to_pylist()
    else:
        rows = [json.loads(line) for line in (root / "meta/episodes.jsonl").read_text().splitlines() if line.strip()]
    return sorted(rows, key=lambda r: r["episode_index"])


def goal_frame_poses(state: np.ndarray, subject: int, task: int, lying_position: str) -> np.ndarray:
    """(n, 6) ``log(T_base_goal⁻¹ T_base_probe)`` of the frames of one episode (the pretraining target)."""
    import pinocchio as pin

    from twin.anatomy import make_subject
    from twin.views import standard_plane
    from twin.spec import LYING_POSITIONS, pose_log
    from twin.world import BED_TOP_M, T_WORLD_BASE

    T_world_torso = np.eye(4)
    T_world_torso[:3, 3] = (LYING_POSITIONS[lying_position], 0.0, BED_TOP_M)
    T_base_goal = np.linalg.inv(T_WORLD_BASE) @ T_world_torso @ standard_plane(make_subject(subject), task).T_torso_probe
    inv_goal = np.linalg.inv(T_base_goal)
    out = np.zeros((len(state), 6))
    for i, s in enumerate(state.astype(float)):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = pin.exp3(s[9:12]), s[6:9]
        out[i] = pose_log(inv_goal @ T)
    return out


def load_frames(roots: Sequence[str | Path], horizon: int, progress: bool = True) -> FrameStore:
    """Decode every frame of the datasets at ``roots`` (LeRobot v3.0 or v2.1 written by ``forceu collect``).

    Raises:
        vla.lerobot_loader.DatasetFormatError: a root that is not a readable dataset.
    """
    from tqdm.auto import tqdm

    from vla.lerobot_loader import LeRobotFrames

    parts: dict[str, list] = {k: [] for k in ("wrist", "side", "ultrasound", "state", "force", "actions",
                                              "action_is_pad", "stage", "goal_pose", "episode", "subjects")}
    prompts: list[str] = []
    episode_offset = 0
    for root in roots:
        root = Path(root)
        frames = LeRobotFrames(root, horizon=horizon, image_cache_mb=256)
        meta = _episode_meta(root)
        ends = np.unique(frames._frame_end)
        starts = np.concatenate([[0], ends[:-1]])
        bar = tqdm(total=len(frames), desc=f"decode {root.name}", disable=not progress, dynamic_ncols=True)
        for e, (a, b) in enumerate(zip(starts, ends)):
            m = meta[e]
            parts["goal_pose"].append(goal_frame_poses(frames.state[a:b], int(m["subject"]), int(m["task_id"]),
                                                       str(m["lying_position"])))
            parts["episode"].append(np.full(b - a, episode_offset + e))
            parts["subjects"].append(np.full(b - a, int(m["subject"])))
            for i in range(a, b):
                item = frames[i]
                parts["wrist"].append(item["wrist_image"].numpy())
                parts["side"].append(item["side_image"].numpy())
                parts["ultrasound"].append(item["ultrasound"].numpy())
                parts["actions"].append(item["actions"].numpy())
                parts["action_is_pad"].append(item["action_is_pad"].numpy())
                prompts.append(item["prompt"])
            bar.update(int(b - a))
        bar.close()
        parts["state"].append(frames.state)
        parts["force"].append(frames.force)
        parts["stage"].append(frames.stage)
        episode_offset += len(starts)
    stacked = {k: np.stack(v) if k in ("wrist", "side", "ultrasound", "actions", "action_is_pad")
               else np.concatenate(v) for k, v in parts.items()}
    return FrameStore(prompts=prompts, **stacked)


# ---------------------------------------------------------------------------------------------- the objective
class AttentionPool(nn.Module):
    """One learned query attending over a token set, then an MLP head: (b, n, d) -> (b, out)."""

    def __init__(self, width: int, heads: int, out: int):
        super().__init__()
        self.query = nn.Parameter(torch.randn(1, 1, width) * 0.02)
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.head = nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.GELU(), nn.Linear(width, out))

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        pooled, _ = self.attn(self.query.expand(tokens.shape[0], -1, -1), tokens, tokens)
        return self.head(pooled[:, 0])


class EncoderPretrainer(nn.Module):
    """The two encoders of a preset's size with their throw-away heads (7 outputs: pose in the goal frame, contact)."""

    def __init__(self, config: VLAConfig):
        super().__init__()
        from vla.layers import PatchViT

        c = config
        self.vision = PatchViT(c.camera_size, 3, c.patch, c.width, c.vision_depth, c.heads, c.mlp_ratio, c.width)
        self.us_encoder = PatchViT(c.us_size, 1, c.us_patch, c.width, c.us_depth, c.heads, c.mlp_ratio, c.width)
        self.camera_head = AttentionPool(c.width, c.heads, 7)
        self.us_head = AttentionPool(c.width, c.heads, 7)

    def camera_tokens(self, wrist: torch.Tensor, side: torch.Tensor) -> torch.Tensor:
        """(b, 2 Tc, d): wrist then side tokens."""
        b = wrist.shape[0]
        tokens = self.vision(torch.cat([wrist, side], dim=0))
        return torch.cat([tokens[:b], tokens[b:]], dim=1)

    def loss(self, batch: dict[str, torch.Tensor], pose_mean: torch.Tensor, pose_std: torch.Tensor):
        target = (batch["goal_pose"] - pose_mean) / pose_std  # (b, 6)
        contact = batch["stage"].float()  # (b,)
        cam = self.camera_head(self.camera_tokens(batch["wrist"], batch["side"]))
        us = self.us_head(self.us_encoder(batch["ultrasound"]))
        l_cam = (cam[:, :6] - target).pow(2).mean() + nn.functional.binary_cross_entropy_with_logits(cam[:, 6], contact)
        per = (us[:, :6] - target).pow(2).mean(-1)
        l_us = (per * contact).sum() / contact.sum().clamp_min(1.0) \
            + nn.functional.binary_cross_entropy_with_logits(us[:, 6], contact)
        return l_cam + l_us, {"camera": float(l_cam.detach()), "ultrasound": float(l_us.detach())}


def _tensor_batch(store: FrameStore, idx: np.ndarray) -> dict[str, torch.Tensor]:
    return {"wrist": torch.from_numpy(store.wrist[idx]), "side": torch.from_numpy(store.side[idx]),
            "ultrasound": torch.from_numpy(store.ultrasound[idx]),
            "goal_pose": torch.from_numpy(store.goal_pose[idx]).float(),
            "stage": torch.from_numpy(store.stage[idx])}


def pretrain_encoders(config: VLAConfig, store: FrameStore, out_dir: str | Path, steps: int = 2000,
                      batch_size: int = 64, lr: float = 1e-3, seed: int = 0, progress: bool = True) -> Path:
    """Pretrain the camera and ultrasound ViTs of ``config``'s size on ``store``; write them to ``out_dir``.

    Returns:
        The folder written (``encoders.safetensors`` + ``encoders.json``).
    """
    from safetensors.torch import save_file
    from tqdm.auto import tqdm

    if len(store) < batch_size:
        raise PretrainError(f"{len(store)} frames are fewer than one batch of {batch_size}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    model = EncoderPretrainer(config)
    pose_mean = torch.tensor(store.goal_pose.mean(0), dtype=torch.float32)
    pose_std = torch.tensor(store.goal_pose.std(0), dtype=torch.float32).clamp_min(1e-6)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=1e-4)
    t0, losses = time.perf_counter(), []
    bar = tqdm(range(steps), desc="pretrain encoders", disable=not progress, dynamic_ncols=True)
    for step in bar:
        for group in opt.param_groups:  # cosine to 5 % of the peak
            group["lr"] = lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * step / max(steps - 1, 1))))
        loss, parts = model.loss(_tensor_batch(store, rng.integers(0, len(store), batch_size)), pose_mean, pose_std)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        bar.set_postfix(loss=f"{losses[-1]:.3f}", refresh=False)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    weights = {f"vision.{k}": v.contiguous() for k, v in model.vision.state_dict().items()}
    weights.update({f"us_encoder.{k}": v.contiguous() for k, v in model.us_encoder.state_dict().items()})
    save_file(weights, str(out / ENCODERS_FILE))
    meta = {"fields": {k: _jsonable(getattr(config, k)) for k in ENCODER_FIELDS}, "steps": steps,
            "batch_size": batch_size, "lr": lr, "seed": seed, "frames": len(store),
            "subjects": sorted({int(s) for s in store.subjects}),
            "objective": "pose in the true plane's frame (6, z-scored) + contact, from camera tokens and from "
                         "ultrasound tokens (contact frames), attention-pooled heads discarded",
            "loss_first_100": float(np.mean(losses[:100])), "loss_last_100": float(np.mean(losses[-100:])),
            "wall_s": time.perf_counter() - t0, "threads": torch.get_num_threads()}
    (out / ENCODERS_META).write_text(json.dumps(meta, indent=1) + "\n")
    return out


def _jsonable(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def load_encoders(model: nn.Module, folder: str | Path, freeze: bool = True) -> None:
    """Load pretrained encoders into a :class:`vla.model.VLAModel` (its ``vision`` and, if built, ``us_encoder``).

    Raises:
        PretrainError: missing files, or encoders of another size than the model's config.
    """
    from safetensors.torch import load_file

    folder = Path(folder)
    if not (folder / ENCODERS_FILE).is_file() or not (folder / ENCODERS_META).is_file():
        raise PretrainError(f"{folder} holds no pretrained encoders ({ENCODERS_FILE} and {ENCODERS_META} expected; "
                            "make them with `forceu train --pretrain-encoders`)")
    fields = json.loads((folder / ENCODERS_META).read_text())["fields"]
    mismatch = {k: (v, _jsonable(getattr(model.config, k))) for k, v in fields.items()
                if _jsonable(getattr(model.config, k)) != v}
    if mismatch:
        raise PretrainError(f"encoders in {folder} were pretrained for other sizes: " +
                            ", ".join(f"{k} {a} (model: {b})" for k, (a, b) in mismatch.items()))
    weights = load_file(str(folder / ENCODERS_FILE))
    for name in ("vision", "us_encoder"):
        module = getattr(model, name, None)
        if module is None:
            continue
        module.load_state_dict({k[len(name) + 1:]: v for k, v in weights.items() if k.startswith(name + ".")})
        if freeze:
            module.requires_grad_(False)
            module.eval()


def export_encoders(checkpoint: str | Path, out_dir: str | Path) -> Path:
    """Write the frozen encoders inside a trained checkpoint as an encoders folder (what :func:`pretrain_encoders`
    writes), so that a run continued from that checkpoint (``forceu train --init-from``, ``forceu dagger``) caches
    tokens with the very encoders its trunk was trained on, rather than with freshly pretrained ones.

    Raises:
        PretrainError: a checkpoint without both encoders (a preset with no ultrasound encoder), or one whose
            encoders were not frozen (``config.frozen_encoders`` false: they are no recipe encoders).
        vla.checkpoint.CheckpointError: an unreadable checkpoint.
    """
    from safetensors.torch import load_file, save_file

    from vla.checkpoint import WEIGHTS, load_config, resolve_checkpoint

    folder = resolve_checkpoint(checkpoint)
    config = load_config(folder)
    if not config.frozen_encoders:
        raise PretrainError(f"checkpoint {folder} was not trained on frozen encoders (config.frozen_encoders is "
                            "false): its encoders are no recipe encoders to export")
    weights = load_file(str(folder / WEIGHTS))
    encoders = {k: v.contiguous() for k, v in weights.items() if k.startswith(("vision.", "us_encoder."))}
    for name in ("vision", "us_encoder"):
        if not any(k.startswith(name + ".") for k in encoders):
            raise PretrainError(f"checkpoint {folder} (preset {config.name!r}) has no {name!r} weights; export the "
                                "encoders from a preset with both a camera and an ultrasound encoder "
                                "(e.g. forceu-vla, pi0.5+us)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_file(encoders, str(out / ENCODERS_FILE))
    meta = {"fields": {k: _jsonable(getattr(config, k)) for k in ENCODER_FIELDS},
            "exported_from": str(checkpoint), "preset": config.name,
            "objective": "exported from a trained checkpoint's frozen encoders (see that run's encoders.json)"}
    (out / ENCODERS_META).write_text(json.dumps(meta, indent=1) + "\n")
    return out


def same_encoders(checkpoint: str | Path, folder: str | Path) -> bool:
    """Whether the encoders folder holds exactly the encoder weights inside ``checkpoint`` (bit for bit)."""
    from safetensors.torch import load_file

    from vla.checkpoint import WEIGHTS, resolve_checkpoint

    weights = load_file(str(resolve_checkpoint(checkpoint) / WEIGHTS))
    stored = load_file(str(Path(folder) / ENCODERS_FILE))
    inside = {k: v for k, v in weights.items() if k.startswith(("vision.", "us_encoder."))}
    return set(inside) == set(stored) and all(torch.equal(inside[k], stored[k]) for k in inside)


def store_stats(store: FrameStore) -> dict[str, dict[str, list[float]]]:
    """Normalisation statistics (pooled and per stage) of a FrameStore's numeric columns."""
    from vla.normalize import in_contact

    valid = ~np.asarray(store.action_is_pad)
    contact = in_contact(np.asarray(store.force))
    out = {}

    def ms(x: np.ndarray) -> dict[str, list[float]]:
        x = x.astype(np.float64)
        return {"mean": [float(v) for v in x.mean(0)], "std": [float(v) for v in x.std(0)]}

    actions = np.asarray(store.actions)
    out["state"], out["force"] = ms(np.asarray(store.state)), ms(np.asarray(store.force))
    out["actions"] = ms(actions[valid])
    for key, mask in (("actions_free", ~contact), ("actions_contact", contact)):
        rows = actions[mask][valid[mask]]
        out[key] = ms(rows) if len(rows) > 1 else dict(out["actions"])
    return out
