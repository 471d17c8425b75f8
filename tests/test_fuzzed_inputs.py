"""Fuzzed input files: every corrupt scenario, room or point cloud gets a typed error naming
the file and the field (or loads and passes the pre-flight checks)."""

from __future__ import annotations

import zlib

import jax
import numpy as np
import pytest

from jaxavoid.campaign import inputs
from jaxavoid.world.scenario import PAPER_CASES, SCENARIO_DIR

FILES = [SCENARIO_DIR / f"{name}.toml" for name in PAPER_CASES] + [
    SCENARIO_DIR / "extra" / "hall_stop.toml"]


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.stem)
def test_fuzzed_scenarios_get_typed_errors(tmp_path, path):
    rng = np.random.default_rng(zlib.crc32(path.stem.encode()))
    out = tmp_path / "fuzzed.toml"
    for label, text in inputs.scenario_mutants(path, rng, 22):
        out.write_text(text)
        error = inputs.check_scenario(out)
        outcome = inputs.classify(error)
        assert outcome != "untyped error", (label, repr(error))
        if label.split(" at ")[0] in ("nan", "inf", "-inf", "huge", "table", "bool"):
            assert outcome == "typed error", label
        if outcome == "typed error" and hasattr(error, "path"):  # this file or its room file
            assert str(out) in str(error) or "room" in str(error), (label, str(error))


def test_fuzzed_point_clouds_get_typed_errors(tmp_path):
    rng = np.random.default_rng(7)
    for i, (label, suffix, data) in enumerate(inputs.cloud_mutants(rng, 50)):
        path = tmp_path / f"cloud{i}{suffix}"
        path.write_bytes(data)
        error = inputs.check_cloud(path)
        outcome = inputs.classify(error)
        if label == "xyz with NaN rows":  # enough finite points remain: a valid cloud
            assert outcome == "accepted", repr(error)
        else:
            assert outcome == "typed error", (label, repr(error))
            assert str(path) in str(error), (label, str(error))


def test_the_toml_writer_round_trips_every_shipped_scenario(tmp_path):
    import tomllib

    for path in FILES:
        with open(path, "rb") as f:
            data = tomllib.load(f)
        assert tomllib.loads(inputs.toml_text(data)) == data
