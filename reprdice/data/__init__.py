"""Datasets: episodes, transitions, the on-disk format, importers and sampling."""

from reprdice.data.dataset import (FORMAT_VERSION, DatasetError, EpisodeDataset, Transitions,
                                   concatenate)
from reprdice.data.importers import (IMPORT_FORMATS, import_d4rl, import_dataset,
                                     import_minari, import_valuedice)
from reprdice.data.io import atomic_write, load_dataset, read_metadata, save_dataset
from reprdice.data.normalizer import Normalizer
from reprdice.data.sampler import Batch, TransitionSampler, counterfactual_table

__all__ = ["FORMAT_VERSION", "IMPORT_FORMATS", "Batch", "DatasetError", "EpisodeDataset",
           "Normalizer", "TransitionSampler", "Transitions", "atomic_write", "concatenate",
           "counterfactual_table",
           "import_d4rl", "import_dataset", "import_minari", "import_valuedice", "load_dataset",
           "read_metadata", "save_dataset"]
