"""Fixtures over a small synthetic DRAMA tree: ``pristine`` (built once per test module) and
``root`` (a fresh copy of it per test, which the test may corrupt)."""

from __future__ import annotations

import shutil

import pytest

from hilmd.data import DramaRolispDataModule


def raw_fixtures(synthetic: dict, name: str):
    """``pristine, root = raw_fixtures(SYN, "bad")`` at a test module's top level."""

    @pytest.fixture(scope="module")
    def pristine(tmp_path_factory):
        r = tmp_path_factory.mktemp(name) / "raw"
        DramaRolispDataModule(str(r), synthetic=synthetic).prepare_data()
        return r

    @pytest.fixture
    def root(pristine, tmp_path):
        r = tmp_path / "raw"
        shutil.copytree(pristine, r)
        return r

    return pristine, root
