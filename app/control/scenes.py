"""Which randomised twin scene a trial or a collection segment shows (``[randomize]``).

Scene ``k`` is drawn from (``randomize.seed``, ``k``) by the twin (``GroundTruth.show_scene``); here is how
``k`` follows from a run: one stream of scenes per seed (a trial batch's seed, a dataset's seed), item by
item (the trial's index, the segment's id). A held-out set with an unseen seed never repeats a scene of
the training data, and a resumed collection shows the same scenes again.
"""

from __future__ import annotations

SCENES_PER_SEED = 1_000_000  # scene k of item i under seed s: s * SCENES_PER_SEED + i


def scene_index(seed: int, item: int) -> int:
    return int(seed) * SCENES_PER_SEED + int(item)
