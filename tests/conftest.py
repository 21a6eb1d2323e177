from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
sys.path.insert(0, str(Path(__file__).parent))  # the oracle module


@pytest.fixture
def paper_path() -> Path:
    return EXAMPLES / "ms372p5s_module.yaml"


@pytest.fixture
def cover_path() -> Path:
    return EXAMPLES / "pack_top_cover.yaml"
