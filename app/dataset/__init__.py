"""Datasets: crash-safe writer, fast reader, check/repair. Imports only numpy, cv2 and the stdlib.

Reading (what the learning code uses)::

    ds = open_dataset(dir)          # ds.meta, len(ds), ds.labels["t_xyz_m"], ds.image(i), ds.images()
    data = load_for_training([dir_a, dir_b])   # images, t_xyz_m, q_wxyz, segment, content_hash, ...

Writing (the collector)::

    w = DatasetWriter.create(dir, meta)        # or DatasetWriter.resume(dir, expected_meta)
    w.append(image_rgb, label)                 # returns the sample's index
    w.close(end=True)

The folder layout and the label/meta keys are in :mod:`app.dataset.format`.
"""

from app.dataset.check import CheckReport, RepairReport, check_dataset, dataset_info, repair_dataset
from app.dataset.format import FORMAT_VERSION, LABEL_KEYS, META_REQUIRED, RESUME_KEYS
from app.dataset.imageproc import STORAGE_SIZE, decode_png, encode_png, to_storage
from app.dataset.reader import Dataset, TrainingData, load_for_training, open_dataset
from app.dataset.writer import DatasetWriter

__all__ = [
    "FORMAT_VERSION",
    "LABEL_KEYS",
    "META_REQUIRED",
    "RESUME_KEYS",
    "STORAGE_SIZE",
    "CheckReport",
    "Dataset",
    "DatasetWriter",
    "RepairReport",
    "TrainingData",
    "check_dataset",
    "dataset_info",
    "decode_png",
    "encode_png",
    "load_for_training",
    "open_dataset",
    "repair_dataset",
    "to_storage",
]
