"""The checkpoint format agents.train writes, read without the training stack (TorchRL, tensordict): what an
evaluator or the main job needs to load an agent."""
from __future__ import annotations

import hashlib
from pathlib import Path

import torch

CKPT_FORMAT = "boxtwin.h2rl/1"


class CheckpointError(ValueError):
    """A checkpoint that cannot be used; the message names the problem and the fix."""


def require_file(path) -> Path:
    """`path` as a Path; CheckpointError (one line) where no file is there. load_checkpoint checks it first, and a
    command may call it alone to refuse a missing checkpoint before any work."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} not found: train one with `python -m agents.train` or pass --checkpoint PATH")
    return path


def load_checkpoint(path, env: str | None = None) -> dict:
    """Read a checkpoint written by agents.train; CheckpointError (one line) if it is not usable."""
    path = require_file(path)
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:  # torch raises several types for a damaged file
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch file ({type(e).__name__}); re-download or retrain it") from None
    if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
        raise CheckpointError(f"checkpoint {path} is not a {CKPT_FORMAT} file; pass a checkpoint written by `python -m agents.train`")
    if env is not None and Path(env).stem != Path(ck["env"]).stem:
        raise CheckpointError(f"checkpoint {path} was trained on env {ck['env']!r}, not {env!r}; pass --env {ck['env']} or a checkpoint for {env}")
    return ck


def checkpoint_digest(path) -> str:
    """The first 16 hex digits of the file's SHA-256: names the exact weights a result was measured with, where a
    shipped path (agents/checkpoints/env2_student.pt) holds other agents over time."""
    return hashlib.sha256(require_file(path).read_bytes()).hexdigest()[:16]
