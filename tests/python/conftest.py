# The Python module's tests (pytest, run by ctest: tests/CMakeLists.txt). They use the module
# of the build tree (PYTHONPATH=build/python) and the CLI beside it ($BLOCKFLOW_CLI), on the
# shipped graphs and real plugins.
import csv
import json
import os
import pathlib
import subprocess
import time

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAPER = ROOT / "graphs" / "paper" / "two_step_fig4-6.json"
FIXTURES = os.environ.get("BLOCKFLOW_FIXTURE_PLUGIN_DIR",
                          str(ROOT / "build" / "tests" / "plugin_fixtures"))


def integrator_graph(omega: float, dt: float, solver: str = "rk4") -> dict:
    """y = integral of sin(omega t) = (1 - cos(omega t)) / omega, recorded with its derivative."""
    return {
        "format": "blockflow-graph/1",
        "simulation": {"t_start": 0, "t_end": 4, "dt": dt, "solver": solver},
        "blocks": {
            "src": {"type": "sine", "params": {"omega": omega}},
            "int": {"type": "integrator"},
            "twice": {"type": "gain", "params": {"k": 2}},
            "rec": {"type": "memory_sink", "params": {"inputs": ["u", "y", "y2"]}},
        },
        "connections": [
            {"from": "src.y", "to": "int.u"},
            {"from": "int.y", "to": "twice.u"},
            {"from": "src.y", "to": "rec.u"},
            {"from": "int.y", "to": "rec.y"},
            {"from": "twice.y", "to": "rec.y2"},
        ],
    }


class Hold:
    """Runs held mid-way by the "hold" fixture plugin (tests/fixtures/hold.cpp, in FIXTURES),
    through two files in `folder`: add_to() a graph, start the run (plugin_path=FIXTURES),
    wait() until it holds, do what is being tested, release()."""

    def __init__(self, folder: pathlib.Path):
        self.signal = folder / "holding"
        self.release_file = folder / "release"

    def add_to(self, graph: dict, at: float, source: str) -> dict:
        """`graph` with a block "hold" fed by `source` ("<block>.<port>"), holding at t >= at."""
        g = json.loads(json.dumps(graph))
        g["blocks"]["hold"] = {"type": "hold", "params": {
            "at": at, "signal": str(self.signal), "release": str(self.release_file)}}
        g["connections"].append({"from": source, "to": "hold.u"})
        return g

    def held(self) -> int:
        """How many runs have held so far."""
        return self.signal.read_text().count("\n") if self.signal.exists() else 0

    def wait(self, runs: int = 1, process: subprocess.Popen = None) -> None:
        """Until `runs` runs hold; fails if `process` ends first. The 5 minutes are a safety net
        against a broken test, never what a test measures."""
        give_up = time.monotonic() + 300
        while self.held() < runs:
            assert process is None or process.poll() is None, (
                f"the process ended before {runs} run(s) held: {process.communicate()}")
            assert time.monotonic() < give_up, f"no {runs} run(s) held in 5 minutes"
            time.sleep(0.001)

    def release(self) -> None:
        self.release_file.touch()


def send_signal(p: subprocess.Popen, sig: int) -> None:
    """Sends `sig` to `p` and waits until a thread of it has taken the signal (no longer
    pending in /proc/<pid>/status), so that its handler has run before the test goes on: a run
    released at once might otherwise finish before a thread of a study saw the stop."""
    p.send_signal(sig)
    give_up = time.monotonic() + 300
    while True:
        try:
            status = pathlib.Path(f"/proc/{p.pid}/status").read_text()
        except FileNotFoundError:
            return
        pending = int(next(line.split()[1] for line in status.splitlines()
                           if line.startswith("ShdPnd:")), 16)
        if not pending >> (sig - 1) & 1:
            return
        assert time.monotonic() < give_up, f"signal {sig} still pending after 5 minutes"
        time.sleep(0.001)


@pytest.fixture
def hold(tmp_path):
    """A Hold in a folder of its own, released at the end whatever happened."""
    folder = tmp_path / "hold"
    folder.mkdir()
    h = Hold(folder)
    yield h
    h.release()


@pytest.fixture(scope="session")
def cli() -> str:
    path = os.environ.get("BLOCKFLOW_CLI")
    if not path:
        pytest.skip("BLOCKFLOW_CLI names no blockflow program")
    return path


def run_cli(cli, *args, cwd=None, check=True):
    """`blockflow ARGS`: its completed process (stdout and stderr as text)."""
    p = subprocess.run([cli, *map(str, args)], capture_output=True, text=True, cwd=cwd)
    if check and p.returncode != 0:
        raise AssertionError(f"blockflow {' '.join(map(str, args))}: exit {p.returncode}\n{p.stderr}")
    return p


def read_csv(path) -> tuple[list[str], np.ndarray]:
    """A csv_sink file: its column names and its numbers, parsed exactly (shortest round-trip)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]], dtype=np.float64)


def read_json(path):
    with open(path) as f:
        return json.load(f)
