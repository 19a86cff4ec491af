"""Fixtures of the CLI tests: one tiny subject shared by the modules that need a model bundle."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def subject(tmp_path_factory) -> Path:
    """A tiny synthetic subject (16^2 maps), written once for the module's tests (read-only to them)."""
    from faceskin.io.model_bundle import write_model
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    path = tmp_path_factory.mktemp("safety") / "subj"
    write_model(path, make_subject(Traits(), seed=0, size=16))
    return path
