"""RandAugment per image: the same bytes whatever the intra-op thread count."""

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
