# blockflow.run: the same numbers as the CLI to the last bit, arrays and their names, overrides,
# dict graphs against closed forms, and the files written with out=.
import json
import math
import shutil
import subprocess
import sys
import threading

import numpy as np
import pytest

import blockflow
from conftest import FIXTURES, PAPER, integrator_graph, read_csv, read_json, run_cli


def bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype="<f8").view("<u8")


def test_the_paper_graph_gives_the_clis_numbers_to_the_last_bit(cli, tmp_path):
    run_cli(cli, "run", PAPER, "--out", tmp_path, "--no-plots", "--quiet")
    names, table = read_csv(tmp_path / "two_step_fig4-6.csv")
    r = blockflow.run(PAPER)
    assert r.status == "completed"
    assert r.out is None and r.files == []
    sink = r.sinks["sink"]
    assert list(sink.dtype.names) == names
    assert sink.shape == (table.shape[0],)
    for k, name in enumerate(names):
        assert np.array_equal(bits(sink[name]), bits(table[:, k])), name
    # metrics.json as the CLI wrote it, every number equal
    assert r.metrics == read_json(tmp_path / "metrics.json")
    rmse = r.metrics["metrics"]["elements"][1]["rmse"]
    assert 0 < rmse < 0.05  # v' of the paper's Fig. 5 after the transient


def test_steps_rows_and_timings():
    r = blockflow.run(PAPER)
    spec = json.loads(PAPER.read_text())
    sim = spec["simulation"]
    steps = round((sim["t_end"] - sim["t_start"]) / sim["dt"])
    assert r.steps == steps
    assert r.t_final == sim["t_end"]
    every = spec["blocks"]["sink"]["params"]["every"]
    assert r.sinks["sink"].shape == (steps // every + 1,)
    assert r.sinks["sink"]["t"][1] - r.sinks["sink"]["t"][0] == pytest.approx(every * sim["dt"])
    # the recorded inputs: delay.y, truth.y (v and its 3 derivatives), stage1 and stage2 (order 4)
    widths = {"delay.y": 1, "truth.y": 4, "diff.stage1": 4, "diff.stage2": 4}
    assert len(r.sinks["sink"].dtype.names) == 1 + sum(widths.values())
    assert r.seconds > 0 and r.build_seconds > 0
    assert r.solver == "rk4"


def test_arrays_share_the_recordings_memory():
    r = blockflow.run(PAPER)
    a = r.sinks["sink"]
    assert not a.flags["OWNDATA"]  # the recording's own memory, not a copy
    assert a.base is not None
    column = a["diff.stage2[1]"]
    assert column.base is not None  # a field is a view of the records
    del r
    assert np.isfinite(a["t"]).all()  # the array keeps the recording alive


def test_overrides_equal_the_clis_set(cli, tmp_path):
    sets = {"diff.R": {"R0": 20, "p": 7, "t_max": 1}, "delay.delay": 0.3, "diff.delta": 0.3,
            "simulation.t_end": 12}
    args = [a for k, v in sets.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    run_cli(cli, "run", PAPER, "--out", tmp_path, "--no-plots", "--quiet", *args)
    r = blockflow.run(PAPER, set=sets)
    assert r.metrics == read_json(tmp_path / "metrics.json")
    assert r.t_final == 12
    names, table = read_csv(tmp_path / "two_step_fig4-6.csv")
    assert np.array_equal(bits(r.sinks["sink"]["diff.stage2[0]"]),
                          bits(table[:, names.index("diff.stage2[0]")]))
    default = blockflow.run(PAPER)
    assert r.metrics != default.metrics


def test_solver_argument_is_simulation_solver():
    a = blockflow.run(PAPER, solver="euler", set={"simulation.t_end": 2, "metrics.t_from": 0})
    b = blockflow.run(PAPER, set={"simulation.t_end": 2, "metrics.t_from": 0, "simulation.solver": "euler"})
    assert a.solver == b.solver == "euler"
    assert np.array_equal(bits(a.sinks["sink"]["diff.stage2[1]"]),
                          bits(b.sinks["sink"]["diff.stage2[1]"]))


@pytest.mark.parametrize("omega", [0.5, 2.0, 7.0])
def test_a_dict_graph_against_its_closed_form(omega):
    dt = 1e-3
    r = blockflow.run(integrator_graph(omega, dt))
    rec = r.sinks["rec"]
    t = rec["t"]
    assert list(rec.dtype.names) == ["t", "src.y", "int.y", "twice.y"]
    assert len(t) == 4001
    np.testing.assert_allclose(rec["src.y"], np.sin(omega * t), rtol=0, atol=1e-15)
    exact = (1 - np.cos(omega * t)) / omega
    # RK4 on a smooth input: error of order (omega dt)^4 over the run
    assert np.max(np.abs(rec["int.y"] - exact)) < 10 * (omega * dt) ** 4 + 1e-14
    assert np.array_equal(rec["twice.y"], 2 * rec["int.y"])


def test_a_dict_graph_equals_its_file(tmp_path):
    doc = json.loads(PAPER.read_text())
    a, b = blockflow.run(doc), blockflow.run(PAPER)
    assert a.metrics == b.metrics
    assert np.array_equal(bits(a.sinks["sink"]["diff.stage2[2]"]),
                          bits(b.sinks["sink"]["diff.stage2[2]"]))


def test_out_writes_the_files_as_the_cli_does(cli, tmp_path):
    ours, theirs = tmp_path / "py", tmp_path / "cli"
    run_cli(cli, "run", PAPER, "--out", theirs, "--no-plots", "--quiet")
    r = blockflow.run(PAPER, out=ours)
    assert r.out == str(ours)
    assert sorted(p.name for p in ours.iterdir() if not p.name.startswith(".")) == sorted(
        p.name for p in theirs.iterdir() if not p.name.startswith("."))
    for name in ("two_step_fig4-6.csv", "metrics.json"):
        assert (ours / name).read_bytes() == (theirs / name).read_bytes(), name
    assert str(ours / "metrics.json") in r.files
    # the recording, read back from the file on first use, equals the one kept in memory
    memory = blockflow.run(PAPER).sinks["sink"]
    assert np.array_equal(bits(r.sinks["sink"].view("<f8")), bits(memory.view("<f8")))


def test_npy_sink_from_memory_and_from_its_file(tmp_path):
    g = integrator_graph(1.0, 1e-2)
    g["blocks"]["rec"] = {"type": "npy_sink", "params": {"path": "rec.npy", "inputs": ["u", "y", "y2"]}}
    memory = blockflow.run(g)
    assert not (tmp_path / "rec.npy").exists()
    files = blockflow.run(g, out=tmp_path)
    loaded = np.load(tmp_path / "rec.npy")
    assert loaded.dtype.names == memory.sinks["rec"].dtype.names
    assert np.array_equal(loaded, memory.sinks["rec"])
    assert np.array_equal(files.sinks["rec"], loaded)


def test_nothing_is_written_without_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    blockflow.run(PAPER)
    blockflow.run(integrator_graph(1.0, 1e-2))
    assert list(tmp_path.iterdir()) == []


def test_plugin_path_loads_a_real_plugin():
    names = {t["name"]: t for t in blockflow.blocks(plugin_path=FIXTURES)}
    assert names["throws_in_step"]["origin"].endswith("throwing.so")
    assert "throws_in_step" not in {t["name"] for t in blockflow.blocks()}


def test_a_sinks_file_is_read_by_its_type_not_its_name(tmp_path):
    g = integrator_graph(1.0, 1e-2)
    g["blocks"]["rec"] = {"type": "npy_sink", "params": {"path": "rec.bin", "inputs": ["u", "y", "y2"]}}
    g["blocks"]["text"] = {"type": "csv_sink", "params": {"path": "text.npy", "inputs": ["u"]}}
    g["connections"].append({"from": "src.y", "to": "text.u"})
    r = blockflow.run(g, out=tmp_path)
    memory = blockflow.run(g)
    assert np.array_equal(r.sinks["rec"], memory.sinks["rec"])
    assert np.array_equal(r.sinks["text"], memory.sinks["text"])


def sine_graph(sink: str, path: str) -> dict:
    """rec records y = amplitude sin(t) every 0.01 s for 1 s: 101 rows."""
    return {
        "format": "blockflow-graph/1",
        "simulation": {"t_start": 0, "t_end": 1, "dt": 0.01},
        "blocks": {"src": {"type": "sine", "params": {"amplitude": 1, "omega": 1}},
                   "rec": {"type": sink, "params": {"path": path}}},
        "connections": [{"from": "src.y", "to": "rec.u"}],
    }


def assert_sine(rec: np.ndarray, amplitude: float, rows: int):
    """rec is amplitude sin(t) at t = 0, 0.01, ... (rows of them)."""
    assert rec.shape == (rows,)
    assert rec["t"][-1] == pytest.approx((rows - 1) * 0.01, rel=1e-15)
    np.testing.assert_allclose(rec["src.y"], amplitude * np.sin(rec["t"]), rtol=1e-15, atol=0)


SINKS = [("csv_sink", "rec.csv"), ("npy_sink", "rec.npy")]


@pytest.mark.parametrize("sink, path", SINKS)
def test_a_runs_recording_stays_its_own_when_a_later_run_rewrites_the_file(tmp_path, sink, path):
    g = sine_graph(sink, path)
    r1 = blockflow.run(g, set={"src.amplitude": 1}, out=tmp_path)
    r2 = blockflow.run(g, set={"src.amplitude": 100}, out=tmp_path)
    r3 = blockflow.run(g, set={"src.amplitude": 7, "simulation.t_end": 0.5}, out=tmp_path)
    assert_sine(r1.sinks["rec"], 1, 101)  # read after two more runs replaced the file
    assert_sine(r3.sinks["rec"], 7, 51)
    assert_sine(r2.sinks["rec"], 100, 101)
    assert r1.sinks["rec"] is r1.sinks["rec"]  # read once, then kept
    assert list(r1.sinks) == ["rec"] and len(r1.sinks) == 1
    # the file itself is the last run's
    assert_sine(blockflow.run(g, set={"src.amplitude": 7, "simulation.t_end": 0.5}).sinks["rec"],
                7, 51)


@pytest.mark.parametrize("sink, path", SINKS)
def test_eight_threads_into_one_folder_each_get_their_own_recording(tmp_path, sink, path):
    g = sine_graph(sink, path)
    runs = {}

    def work(k):
        while True:  # the folder takes one run at a time; the others are refused, and retry
            try:
                runs[k] = blockflow.run(g, set={"src.amplitude": k + 1}, out=tmp_path)
                return
            except blockflow.GraphError as e:
                assert "is in use by another blockflow run" in str(e)

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for k in range(8):
        assert_sine(runs[k].sinks["rec"], k + 1, 101)


def test_many_runs_kept_open_read_their_own_files(tmp_path):
    # More Runs alive than the files the package keeps open (64), in a process that may open
    # 256 files: the oldest are read as later runs come, each its own run's rows still, and
    # the descriptors do not run out.
    script = f"""
import resource, numpy as np, blockflow, json
resource.setrlimit(resource.RLIMIT_NOFILE, (256, resource.getrlimit(resource.RLIMIT_NOFILE)[1]))
g = json.loads({json.dumps(json.dumps(sine_graph("npy_sink", "rec.npy")))})
runs = [blockflow.run(g, set={{"src.amplitude": k + 1}}, out={str(tmp_path)!r}) for k in range(400)]
print(json.dumps([float(np.max(r.sinks["rec"]["src.y"])) for r in runs]))
"""
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    peaks = json.loads(p.stdout)
    assert peaks == [pytest.approx((k + 1) * np.sin(1.0), rel=1e-15) for k in range(400)]
