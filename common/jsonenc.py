"""One JSON encoder for everything we publish or record (msgspec, numpy-aware)."""

from __future__ import annotations

from typing import Any

import msgspec
import numpy as np


def _hook(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


encoder = msgspec.json.Encoder(enc_hook=_hook)


def encode(obj: Any) -> bytes:
    return encoder.encode(obj)

