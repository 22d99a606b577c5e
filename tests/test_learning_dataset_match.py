"""A model recognises the dataset it was trained on: by the bit-exact fingerprint, or by its content
when a solver change moved the results in the last bits only; any other dataset is refused."""

import numpy as np
import pytest

from pcr_core import InverseModel, ParallelRobot
from pcr_core.dataset import generate_dataset
from pcr_core.dataset_file import (
    CONTENT_ATOL,
    Dataset,
    content_differences,
    content_summary,
    dataset_fingerprint,
    load_dataset,
)
from pcr_core.errors import PCRInputError
from pcr_core.learning.evaluation import check_training_dataset


@pytest.fixture(scope="module")
def shipped():
    return InverseModel.load()


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory, shipped):
    """The shipped model's dataset, regenerated with its recorded settings."""
    d = shipped.metadata["dataset"]
    out = tmp_path_factory.mktemp("regen") / "paper"
    generate_dataset(
        out,
        n=d["n_samples"],
        seed=d["seed"],
        chunk_size=d["chunk_size"],
        mode=d["mode"],
        robot=ParallelRobot.from_preset(d["preset"]),
        preset=d["preset"],
        workers=1,
        progress=False,
    )
    return load_dataset(out)


def _variant(ds, **changes):
    arrays = {k: v.copy() for k, v in ds.arrays.items()}
    for key, fn in changes.items():
        arrays[key] = fn(arrays[key])
    meta = dict(ds.metadata, summary=dict(ds.metadata["summary"], fingerprint=dataset_fingerprint(arrays)))
    return Dataset(ds.path, arrays, meta)


def test_regenerated_dataset_is_the_shipped_models(shipped, regenerated):
    assert (
        content_differences(shipped.metadata["dataset"]["content"], content_summary(regenerated.arrays)) == []
    )
    assert check_training_dataset(shipped, regenerated) in (
        "fingerprint",
        "content (fingerprint differs in the last bits)",
    )


def test_last_bit_changes_keep_the_content(shipped, regenerated):
    moved = _variant(regenerated, positions=lambda p: p + 1e-13)
    assert moved.fingerprint != regenerated.fingerprint
    assert check_training_dataset(shipped, moved) == "content (fingerprint differs in the last bits)"


@pytest.mark.parametrize(
    "change, why",
    [
        (dict(positions=lambda p: p + 10 * CONTENT_ATOL["positions"]), "positions_mean"),
        (dict(tensions=lambda t: t * (1 + 1e-4)), "tensions_mean"),
        (dict(converged=lambda c: np.r_[~c[:1], c[1:]]), "n_converged"),
    ],
)
def test_other_data_is_refused_with_the_difference(shipped, regenerated, change, why):
    with pytest.raises(PCRInputError, match=f"not the one this model was trained on.*{why}"):
        check_training_dataset(shipped, _variant(regenerated, **change))


def test_swapped_convergence_flags_are_a_difference():
    arrays = {
        "converged": np.array([True, False, True]),
        "tensions": np.ones((3, 9)),
        "positions": np.zeros((3, 3)),
    }
    other = dict(arrays, converged=np.array([False, True, True]))
    diffs = content_differences(content_summary(arrays), content_summary(other))
    assert diffs and diffs[0].startswith("converged_sha256")
