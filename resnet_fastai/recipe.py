"""The paper's data recipe (2.3): presize to 460, augment and crop to 224 on the batch,
ImageNet statistics; one definition for training, validation and inference."""
from fastai.vision.all import (CategoryBlock, DataBlock, ImageBlock, IntToFloatTensor, Normalize, Pipeline,
                               RandomSplitter, Resize, ToTensor, aug_transforms, get_image_files, imagenet_stats,
                               parent_label)
import torchvision

from . import ARCH_NAMES

PRESIZE, SIZE = 460, 224
ARCHS = {name: getattr(torchvision.models, name) for name in ARCH_NAMES}


def item_tfms(presize=PRESIZE):
    return [Resize(presize)]


def batch_tfms(size=SIZE):
    return [*aug_transforms(size=size), Normalize.from_stats(*imagenet_stats)]


def class_images(folder):
    """Images inside the class subfolders only (the crops folder also holds figures)."""
    return get_image_files(folder).filter(lambda p: p.parent != folder)


def dataloaders(folder, bs=32, seed=42, presize=PRESIZE, size=SIZE, valid_pct=0.2, num_workers=None):
    """ImageNet-style folder (one subfolder per class) -> DataLoaders, 20% seeded validation;
    `num_workers` None is fastai's default (one worker per CPU core)."""
    from pathlib import Path
    folder = Path(folder)
    block = DataBlock(blocks=(ImageBlock, CategoryBlock), get_items=class_images,
                      splitter=RandomSplitter(valid_pct=valid_pct, seed=seed), get_y=parent_label,
                      item_tfms=item_tfms(presize), batch_tfms=batch_tfms(size))
    workers = {} if num_workers is None else {"num_workers": num_workers}
    return block.dataloaders(folder, bs=bs, **workers)


def validation_pipelines(presize=PRESIZE, size=SIZE):
    """(item, batch) pipelines exactly as the validation set runs them (split_idx 1)."""
    item = Pipeline([*item_tfms(presize), ToTensor()], split_idx=1)
    batch = Pipeline([IntToFloatTensor(), *batch_tfms(size)], split_idx=1)
    return item, batch
