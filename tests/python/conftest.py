# The Python module's tests (pytest, run by ctest: tests/CMakeLists.txt). They use the module
# of the build tree (PYTHONPATH=build/python) and the CLI beside it ($BLOCKFLOW_CLI), on the
# shipped graphs and real plugins.
import csv
import json
import os
import pathlib
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
PAPER = ROOT / "graphs" / "paper" / "two_step_fig4-6.json"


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
