"""RandAugment over a batch, one draw of ops per image."""

from __future__ import annotations

from contextlib import contextmanager

import torch

from .config import AUGMENT_OPS


@contextmanager
def one_intra_op_thread():
    """Runs the block with one intra-op thread and restores the count after."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


# RandAugment's ops that move pixels (the rest change their values only).
GEOMETRIC = ("ShearX", "ShearY", "TranslateX", "TranslateY", "Rotate")

def randaugment(ops: int, magnitude: int, which: str = "all"):
    """torchvision's RandAugment with `ops` ops a draw at `magnitude`, from all its ops or only
    the photometric ones: the one construction both trainers use."""
    from torchvision.transforms import v2

    if which not in AUGMENT_OPS:
        raise ValueError(f"augmentation ops {which!r}: expected one of {AUGMENT_OPS}")
    if which == "all":
        return v2.RandAugment(num_ops=ops, magnitude=magnitude)

    class PhotometricRandAugment(v2.RandAugment):
        """RandAugment without shears, translations and rotations: at magnitude 9 a translation
        moves a 128 px image by 17 px, several times the few pixels that tell the route's lateral
        aim (docs/experiments.md)."""

        _AUGMENTATION_SPACE = {k: v for k, v in v2.RandAugment._AUGMENTATION_SPACE.items() if k not in GEOMETRIC}

    return PhotometricRandAugment(num_ops=ops, magnitude=magnitude)


def randaugment_each(augment, x: torch.Tensor) -> torch.Tensor:
    """`augment` applied to each image of the uint8 NCHW batch `x` on its own (a different draw of
    ops per image, as RandAugment means it).

    One image's ops are too small to gain from intra-op threads, and with two threads they lose
    much whenever another process holds a core (see docs/experiments.md, "RandAugment's
    threads"); the images are the same bytes with any thread count (tested)."""
    with one_intra_op_thread():
        return torch.stack([augment(im) for im in x])
