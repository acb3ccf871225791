import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# The independent numpy implementation lives with the benchmarks.
sys.path.insert(0, str(ROOT / "benches"))

# Every Ray node a test starts (embedded by `thz sweep`, or by `ray start`) stays on the
# loopback: Ray keeps 127.0.0.2 as given (it would turn 127.0.0.1 into the machine's
# address), sends no usage statistics, and keeps its session files in a directory of
# this test run, apart from any other Ray on the machine.
os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
os.environ["THZCORE_RAY_NODE_IP"] = "127.0.0.2"
_RAY_TMP = tempfile.mkdtemp(prefix="thzray-", dir="/tmp")  # short: Ray's socket paths are length-limited
os.environ["THZCORE_RAY_TEMP_DIR"] = _RAY_TMP
atexit.register(shutil.rmtree, _RAY_TMP, True)


@pytest.fixture(scope="session")
def scenario():
    import thzcore

    return thzcore.Scenario()
