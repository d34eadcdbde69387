"""The train job's handling of what it cannot train on: one-line errors, nothing written."""

from __future__ import annotations

from pathlib import Path

import pytest

from pipelines.engine.rundir import RunDir
from pipelines.errors import BadInput
from pipelines.jobs import train as train_job
from recontrain.data.datasets import split_of_meshes
from tests.conftest import copy_run


def test_a_prior_that_cannot_be_fitted_is_a_one_line_error(
    tiny_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = RunDir(copy_run(tiny_run, tmp_path / "run"))

    def degenerate(*_: object, **__: object) -> None:  # what scikit-learn raises on collapsed samples
        raise ValueError(
            "Fitting the mixture model failed because some components have ill-defined empirical covariance "
            "(for instance caused by singleton or collapsed samples). Try fewer components."
        )

    monkeypatch.setattr(train_job, "fit_prior", degenerate)
    splits = split_of_meshes(run.stage_dir("meshes"))
    with pytest.raises(BadInput) as err:
        train_job._train_prior(run, splits, run.load_config())
    message = str(err.value)
    assert "\n" not in message and message.startswith("the grasp prior could not be fitted to ")
    assert message.endswith("some components have ill-defined empirical covariance")
    assert not (run.root / "models" / "prior").exists()
