"""Shared fixtures: the repository's data, a generated building, the CLI binary."""

import os
import pathlib
import shutil

import pytest

import fluidmas

ROOT = pathlib.Path(__file__).resolve().parents[3]
DATA = ROOT / "data"
STARTUP = DATA / "scenarios" / "startup30s.toml"
DAY = DATA / "scenarios" / "day30min.toml"


@pytest.fixture(scope="session")
def building(tmp_path_factory) -> str:
    """A generated building of 2 zones × 3 consumers (one pump a zone), a 20-s scenario."""
    return fluidmas.generate_building(tmp_path_factory.mktemp("building"), 2, 3, seed=3, duration=20.0)


@pytest.fixture(scope="session")
def cli() -> str:
    """The `fluidmas` binary: $FLUIDMAS_CLI, or target/release/fluidmas of $CARGO_TARGET_DIR or
    the checkout; skipped without one unless $FLUIDMAS_REQUIRE_CLI is set (CI)."""
    candidates = [os.environ.get("FLUIDMAS_CLI")]
    target = os.environ.get("CARGO_TARGET_DIR")
    candidates += [os.path.join(target, "release", "fluidmas") if target else None, str(ROOT / "target/release/fluidmas")]
    candidates.append(shutil.which("fluidmas"))
    for c in candidates:
        if c and os.access(c, os.X_OK):
            return c
    if os.environ.get("FLUIDMAS_REQUIRE_CLI"):
        pytest.fail("the fluidmas CLI binary was not found (FLUIDMAS_CLI, CARGO_TARGET_DIR/release/fluidmas)")
    pytest.skip("the fluidmas CLI binary is not built (cargo build --release -p fluidmas)")
