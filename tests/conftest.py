import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The independent numpy implementation lives with the benchmarks.
sys.path.insert(0, str(ROOT / "benches"))


@pytest.fixture(scope="session")
def scenario():
    import thzcore

    return thzcore.Scenario()
