"""RandAugment per image: the same bytes whatever the intra-op thread count; its photometric subset."""

import pytest
import torch
from torchvision.transforms import v2

from tether_train.augment import randaugment_each


def test_the_augmented_images_do_not_depend_on_the_thread_count_and_the_count_is_restored():
    aug = v2.RandAugment(num_ops=2, magnitude=9)
    x = torch.randint(0, 256, (16, 3, 128, 128), dtype=torch.uint8, generator=torch.Generator().manual_seed(3))
    before = torch.get_num_threads()
    outs = []
    try:
        for threads in (2, 1):
            torch.set_num_threads(threads)
            torch.manual_seed(0)
            outs.append(randaugment_each(aug, x))
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(before)
    assert outs[0].dtype == torch.uint8 and outs[0].shape == x.shape
    assert not torch.equal(outs[0], x), "RandAugment changed nothing: the test compares nothing"
    assert torch.equal(outs[0], outs[1])


def test_photometric_randaugment_moves_no_pixel():
    from tether_train.augment import randaugment

    # Left half black, right half white: a value-only op keeps each half uniform away from the
    # edge (sharpness blurs one pixel each side of it); a shear, translation or rotation of 17 px
    # or 9 degrees at magnitude 9 does not.
    x = torch.zeros(1, 3, 32, 128, dtype=torch.uint8)
    x[..., 64:] = 255
    torch.manual_seed(0)
    for which, moved in (("photometric", False), ("all", True)):
        aug = randaugment(2, 9, which)
        seen = False
        for _ in range(60):
            y = randaugment_each(aug, x)[0]
            left, right = y[..., :62], y[..., 66:]
            uniform = bool((left == left[..., :1, :1]).all() and (right == right[..., :1, :1]).all())
            seen |= not uniform
        assert seen == moved, which
    with pytest.raises(ValueError, match="augmentation ops"):
        randaugment(2, 9, "geometric")
