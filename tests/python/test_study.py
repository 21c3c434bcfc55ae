# blockflow.study: runs.csv and summary.csv as structured arrays, the same files as the CLI's,
# a dict study, tuning, and the statistics recomputed from the runs.
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

import blockflow
from conftest import FIXTURES, PAPER, ROOT, Hold, run_cli

NOISE = ROOT / "graphs" / "paper" / "two_step_noise_fig7-10.json"


def small_study(tmp_path) -> dict:
    """Two R values by two noise levels, three seeds each, on 2 s of the noise graph."""
    return {
        "format": "blockflow-study/1",
        "graph": str(NOISE),
        "set": {"simulation.t_end": 2, "metrics.t_from": 1},
        "grid": {"diff.R": [6, 20], "noise.sigma": {"logspace": [-4, -3, 2]}},
        "replicates": 3,
        "seeds": ["noise.seed"],
        "seed": 5,
    }


def test_a_dict_study_gives_the_clis_files(cli, tmp_path):
    s = small_study(tmp_path)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(s))
    run_cli(cli, "study", path, "--out", tmp_path / "cli", "--jobs", 2, "--quiet")
    ours = blockflow.study(s, jobs=2, out=tmp_path / "py")
    for name in ("runs.csv", "summary.csv"):
        assert (tmp_path / "py" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes()
    assert ours.status == "completed" and ours.done == 12 and ours.failed == 0
    assert ours.out == str(tmp_path / "py")


def test_runs_and_summary_arrays(tmp_path):
    st = blockflow.study(small_study(tmp_path), jobs=2)
    assert st.out is None  # a temporary folder, gone
    runs, summary = st.runs, st.summary
    assert runs.shape == (12,) and summary.shape == (4,)
    assert runs["run"].tolist() == list(range(12))
    assert runs["point"].dtype == np.int64 and runs["diff.R"].dtype == np.int64
    assert runs["noise.sigma"].dtype == np.float64
    assert set(runs["status"]) == {"ok"}
    assert runs["error"].dtype.kind == "U" and set(runs["error"]) == {""}
    assert runs["noise.seed"].dtype == np.int64 and len(set(runs["noise.seed"])) == 12
    metric = "metrics.diff.stage2[1].rmse"
    assert metric in runs.dtype.names
    for p in range(4):
        v = runs[metric][runs["point"] == p]
        mean, std = v.mean(), v.std(ddof=1)
        assert summary["n"][p] == 3
        assert summary[metric + ".mean"][p] == pytest.approx(mean, rel=1e-14)
        assert summary[metric + ".std"][p] == pytest.approx(std, rel=1e-12)
        # Student t's 97.5% quantile with 2 degrees of freedom, in closed form
        q = 0.975
        t = (2 * q - 1) * math.sqrt(2 / (4 * q * (1 - q)))
        half = t * std / math.sqrt(3)
        assert summary[metric + ".ci95_high"][p] == pytest.approx(mean + half, rel=1e-12)
    assert st.info["format"] == "blockflow-study-result/1"
    assert st.minimize is None


def test_each_run_equals_a_single_run(tmp_path):
    st = blockflow.study(small_study(tmp_path), jobs=1)
    row = st.runs[7]
    r = blockflow.run(NOISE, set={"simulation.t_end": 2, "metrics.t_from": 1,
                                  "diff.R": int(row["diff.R"]),
                                  "noise.sigma": float(row["noise.sigma"]),
                                  "noise.seed": int(row["noise.seed"])})
    e = r.metrics["metrics"]["elements"][1]
    assert e["estimate"] == "diff.stage2[1]"
    assert row["metrics.diff.stage2[1].rmse"] == e["rmse"]


def test_a_tuning_study(tmp_path):
    s = small_study(tmp_path)
    del s["grid"]["diff.R"]
    s["grid"]["noise.sigma"] = [1e-3]
    s["replicates"] = 2
    s["minimize"] = {"metric": "metrics.diff.stage2[1].rmse", "over": {"diff.R": [2, 200]},
                     "scale": "log", "tol": 0.05}
    st = blockflow.study(s, jobs=2)
    assert st.minimize.shape == (1,)
    argmin = st.minimize["diff.R.argmin"][0]
    assert 2 <= argmin <= 200
    tried = st.summary["diff.R"]
    best = st.summary["metrics.diff.stage2[1].rmse.mean"].argmin()
    assert tried[best] == pytest.approx(argmin)


def test_a_bad_study_raises_graph_error(tmp_path):
    s = small_study(tmp_path)
    s["grid"]["diff.nope"] = [1]
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.study(s)
    assert e.value.file == "<dict>"
    assert e.value.pointer.startswith("/grid")


def test_a_whole_number_beyond_int64_reads_back_exactly(cli, tmp_path):
    s = small_study(tmp_path)
    s["grid"] = {"source.amplitude": [2**63, 1], "noise.sigma": [0]}
    s["replicates"] = 1
    path = tmp_path / "s.json"
    path.write_text(json.dumps(s))
    run_cli(cli, "study", path, "--out", tmp_path / "cli", "--quiet", check=False)
    ours = blockflow.study(path, out=tmp_path / "py")
    assert (tmp_path / "py" / "runs.csv").read_bytes() == (tmp_path / "cli" / "runs.csv").read_bytes()
    for table in (ours.runs, ours.summary):
        assert table["source.amplitude"].dtype == np.uint64
        assert table["source.amplitude"].tolist() == [2**63, 1]
    # a column no 64-bit type holds is kept exact, as Python's ints
    s["grid"]["source.amplitude"] = [-1, 2**63]
    assert blockflow.study(s).runs["source.amplitude"].tolist() == [-1, 2**63]


def test_a_temporary_folder_that_holds_the_runs_files_is_kept(tmp_path):
    s = small_study(tmp_path)
    s["grid"] = {"diff.R": [6]}
    s["replicates"] = 2
    s["keep_outputs"] = True
    st = blockflow.study(s)
    assert st.out is not None  # not removed: the runs' recordings are there
    try:
        for run in range(2):
            files = os.listdir(os.path.join(st.out, "runs", str(run)))
            assert any(f.endswith(".csv") for f in files), files
        assert st.runs.shape == (2,)
    finally:
        shutil.rmtree(st.out)


def test_ctrl_c_during_the_check_of_a_long_axis(tmp_path):
    # 200 000 values, the last of which the check refuses: without a stop the check goes on to
    # it and raises GraphError. A thread of the same process sends SIGINT once the main thread
    # is inside the study's check (the call under way, with the GIL released).
    script = f"""
import dis, os, signal, sys, threading
import blockflow
values = [0.5] * 199999 + [-1]
study = {{"format": "blockflow-study/1", "graph": {str(PAPER)!r}, "grid": {{"diff.delta": values}}}}
main = threading.main_thread().ident
code = blockflow.study.__code__
calls = [i.offset for i in dis.get_instructions(code) if i.opname == "CALL"]

def interrupt():
    while True:  # until the main thread is in a call of blockflow.study, not running Python
        f = sys._current_frames().get(main)
        if f is not None and f.f_code is code and f.f_lasti in calls:
            os.kill(os.getpid(), signal.SIGINT)
            return
        threading.Event().wait(0.001)

threading.Thread(target=interrupt, daemon=True).start()
try:
    blockflow.study(study, jobs=1)
    print("returned")
except KeyboardInterrupt:
    print("KeyboardInterrupt")
except blockflow.GraphError as e:
    print("GraphError", e.pointer)
"""
    temp = tmp_path / "temp"  # where study() makes its temporary folder
    temp.mkdir()
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=600, cwd=tmp_path, env=dict(os.environ, TMPDIR=str(temp)))
    assert p.stdout.strip() == "KeyboardInterrupt", p.stdout + p.stderr
    # No run started: nothing written, no folder left.
    assert os.listdir(tmp_path) == ["temp"] and not os.listdir(temp)


def test_ctrl_c_keeps_the_finished_runs_of_a_study_without_out(tmp_path):
    # SIGINT while run 3 of 6 is held (hold.at 1 at the second point, beyond t_end at the
    # first): the temporary folder, which holds runs 0-2, stays, the KeyboardInterrupt's note
    # names it, and resume=True there runs the rest.
    temp = tmp_path / "temp"
    temp.mkdir()
    hold = Hold(tmp_path)
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps(hold.add_to(json.loads(NOISE.read_text()), 1, "delay.y")))
    s = small_study(tmp_path)
    s["graph"] = str(graph)
    s["grid"] = {"hold.at": [1000, 1]}
    script = f"""
import json, os, pathlib, signal, sys, threading
import blockflow
study = json.loads({json.dumps(json.dumps(s))})

def interrupt():
    while not os.path.exists({str(hold.signal)!r}):  # until run 3 holds
        threading.Event().wait(0.001)
    os.kill(os.getpid(), signal.SIGINT)  # taken by this thread before kill returns
    pathlib.Path({str(hold.release_file)!r}).touch()

threading.Thread(target=interrupt, daemon=True).start()
try:
    blockflow.study(study, jobs=1, plugin_path={str(FIXTURES)!r})
    print(json.dumps(["returned"]))
except KeyboardInterrupt as e:
    print(json.dumps(["KeyboardInterrupt"] + getattr(e, "__notes__", [])))
"""
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                       timeout=600, env=dict(os.environ, TMPDIR=str(temp)))
    outcome = json.loads(p.stdout)
    assert outcome[0] == "KeyboardInterrupt", p.stdout + p.stderr
    [kept] = os.listdir(temp)
    folder = temp / kept
    assert outcome[1:] == [f"the study's files so far are kept in {folder} "
                           f"(study(..., out={str(folder)!r}, resume=True) runs the rest)"]
    log = (folder / "runs.csv.partial").read_text().splitlines()
    assert [row.split(",")[0] for row in log[1:]] == ["0", "1", "2"]
    st = blockflow.study(s, jobs=2, out=folder, resume=True, plugin_path=FIXTURES)
    assert st.status == "completed" and st.resumed == 3 and st.done == 6
    assert st.runs["run"].tolist() == list(range(6))
