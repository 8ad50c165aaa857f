"""Datasets: teacher collection, Minari storage, ids and aliases, and the arrays training reads.

- Ids: :func:`parse_dataset_id` (``droneoffline/<task>/<kind>-v<N>`` for the suite,
  ``local/...`` for a user's own), :func:`resolve` for one that must exist here.
- Storage: :func:`load` (``minari.load_dataset`` with clear errors), :func:`write_dataset`
  (atomic, never overwrites), :func:`list_local`, :func:`datasets_root`.
- Training data: :func:`to_replay_buffer` (a d3rlpy buffer) and :func:`qlearning_dataset`
  (D4RL's dict), each episode's T+1 observations aligned to its T actions.
- The suite: :mod:`droneoffline.data.suite` (builds from recipes, content hashes, cards) and
  :mod:`droneoffline.data.mirrors` (``datasets get`` and ``release``).
"""

from droneoffline.data.collect import CollectionError, Episode, collect_episodes
from droneoffline.data.convert import DatasetContentError, qlearning_dataset, to_arrays, to_replay_buffer
from droneoffline.data.ids import KINDS, DatasetId, DatasetIdError, parse_dataset_id
from droneoffline.data.reference import ReferenceScores, normalized_score, reference_scores
from droneoffline.data.storage import (
    DatasetExistsError,
    DatasetFileError,
    datasets_root,
    list_local,
    load,
    resolve,
    unlisted_local,
    write_dataset,
)

__all__ = [
    "KINDS",
    "CollectionError",
    "DatasetContentError",
    "DatasetExistsError",
    "DatasetFileError",
    "DatasetId",
    "DatasetIdError",
    "Episode",
    "ReferenceScores",
    "collect_episodes",
    "datasets_root",
    "list_local",
    "load",
    "normalized_score",
    "parse_dataset_id",
    "qlearning_dataset",
    "reference_scores",
    "resolve",
    "to_arrays",
    "to_replay_buffer",
    "unlisted_local",
    "write_dataset",
]
