"""Where each raw output lives in the network's flat output vector (window_spec.OUTPUTS order).

Shared by the numpy decoder, the torch twin and the losses, so that all agree by construction.
Works on numpy arrays and torch tensors alike (only slicing and reshape are used).
"""

from __future__ import annotations

from typing import Any

from ..window_spec import CONDITIONS, OUTPUTS, output_size


def _slices() -> dict[str, tuple[slice, tuple[int, ...]]]:
    out, start = {}, 0
    for name, (shape, _) in OUTPUTS.items():
        size = 1
        for d in shape:
            size *= d
        out[name] = (slice(start, start + size), shape)
        start += size
    return out


OUTPUT_SLICES: dict[str, tuple[slice, tuple[int, ...]]] = _slices()
OUTPUT_SIZE: int = output_size()
CONDITION_NAMES: tuple[str, ...] = tuple(CONDITIONS)

# Indices (into the 22 body joints) of the six contact joints, in OUTPUTS["contact"] order.
CONTACT_JOINTS: tuple[int, ...] = (7, 10, 8, 11, 20, 21)


def split_outputs(flat: Any) -> dict[str, Any]:
    """Flat outputs (..., OUTPUT_SIZE) -> {name: (..., *shape)} views, numpy or torch."""
    if flat.shape[-1] != OUTPUT_SIZE:
        raise ValueError(f"expected {OUTPUT_SIZE} outputs per frame, got {flat.shape[-1]}")
    lead = tuple(flat.shape[:-1])
    return {k: flat[..., s].reshape(lead + shape) for k, (s, shape) in OUTPUT_SLICES.items()}


def join_outputs(parts: dict[str, Any], xp: Any) -> Any:
    """Inverse of :func:`split_outputs`: {name: (..., *shape)} -> (..., OUTPUT_SIZE).

    ``xp`` is the array module (numpy or torch) whose ``concatenate``/``cat`` joins the parts.
    """
    flat = []
    for name, (_, shape) in OUTPUT_SLICES.items():
        a = parts[name]
        lead = tuple(a.shape[: len(a.shape) - len(shape)])
        flat.append(a.reshape(lead + (-1,)))
    cat = getattr(xp, "concatenate", None) or xp.cat
    return cat(flat, -1)
