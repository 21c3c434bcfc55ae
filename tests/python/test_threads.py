# The GIL is released while a diagram runs: Python runs alongside, and runs in two threads go at
# once, each with its own numbers. Ctrl-C stops a run cleanly, keeping its partial outputs. Runs
# are caught in the middle by the "hold" fixture plugin (conftest.Hold), never by the clock; how
# much faster two threads are is a benchmark's row (bench/python_run.py).
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import blockflow
from conftest import FIXTURES, PAPER, integrator_graph, send_signal


def check_integrator_run(r, omega, dt):
    """The run of integrator_graph(omega, dt) whole, against its closed form."""
    assert r.status == "completed"
    rec = r.sinks["rec"]
    t = rec["t"]
    assert len(t) == 4001
    exact = (1 - np.cos(omega * t)) / omega
    assert np.max(np.abs(rec["int.y"] - exact)) < 10 * (omega * dt) ** 4 + 1e-14


def in_thread(f, *args, **kwargs):
    """Starts f(*args, **kwargs) in a thread; returns the thread and a dict that gets its
    "result" or its "error"."""
    out = {}

    def work():
        try:
            out["result"] = f(*args, **kwargs)
        except BaseException as e:  # noqa: B036 - handed to the test's thread
            out["error"] = e

    t = threading.Thread(target=work)
    t.start()
    return t, out


def test_python_runs_while_a_diagram_runs(hold):
    # The run holds at t = 2 until this thread, running Python all the while, lets it go: were
    # the GIL kept by the run, hold.wait() could not even look for the signal file.
    g = hold.add_to(integrator_graph(2.0, 1e-3), at=2, source="src.y")
    t, out = in_thread(blockflow.run, g, plugin_path=FIXTURES)
    hold.wait()
    squares = [k * k for k in range(100000)]  # Python work while the run is under way
    assert t.is_alive() and hold.held() == 1
    hold.release()
    t.join()
    assert "error" not in out, out
    assert sum(squares) == (100000 - 1) * 100000 * (2 * 100000 - 1) // 6
    check_integrator_run(out["result"], 2.0, 1e-3)


def test_two_threads_do_two_runs_at_once(hold):
    # Both runs hold at once (the second could not get there while the first kept the GIL),
    # then both finish, each with its own numbers.
    runs = [(omega, in_thread(blockflow.run, hold.add_to(integrator_graph(omega, 1e-3), at=1,
                                                          source="src.y"), plugin_path=FIXTURES))
            for omega in (0.5, 7.0)]
    hold.wait(2)
    assert all(t.is_alive() for _, (t, _) in runs)
    hold.release()
    for omega, (t, out) in runs:
        t.join()
        assert "error" not in out, out
        check_integrator_run(out["result"], omega, 1e-3)


SCRIPT = """
import json, sys, blockflow
print("started", flush=True)
try:
    blockflow.run(json.loads(sys.argv[1]), out=sys.argv[2], plugin_path=sys.argv[3])
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
    sys.exit(3)
"""


def test_ctrl_c_interrupts_a_run_and_keeps_its_partial_outputs(tmp_path, hold):
    # Held at t = 5 (the sink records every 80th step of 0.125 ms: 501 rows by then), SIGINT,
    # released: the run stops at that step.
    g = hold.add_to(json.loads(PAPER.read_text()), at=5, source="source.y")
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, json.dumps(g), str(tmp_path),
                          FIXTURES], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "started"
    hold.wait(1, p)
    send_signal(p, signal.SIGINT)
    hold.release()
    out, err = p.communicate(timeout=300)  # a safety net: the run ends at once
    assert p.returncode == 3, err
    assert out.strip() == "KeyboardInterrupt"
    partial = tmp_path / "two_step_fig4-6.csv.partial"
    rows = partial.read_text().splitlines()
    assert rows[0].startswith("t,")
    assert len(rows) == 1 + 501  # the header, t = 0, 0.01, ..., 5
    assert float(rows[-1].split(",")[0]) == pytest.approx(5, abs=1e-12)
    assert rows[-1].count(",") == rows[0].count(",")  # whole rows
    assert (tmp_path / "metrics.json.partial").exists()
    assert not (tmp_path / "two_step_fig4-6.csv").exists()


def test_python_handles_sigint_again_after_a_run():
    blockflow.run(PAPER, set={"simulation.t_end": 1, "metrics.t_from": 0})
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)  # not slept through: the signal is delivered before os.kill returns


STUDY_SCRIPT = """
import json, sys, blockflow
print("started", flush=True)
try:
    blockflow.study(json.loads(sys.argv[1]), jobs=2, out=sys.argv[2], plugin_path=sys.argv[3])
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
    sys.exit(3)
"""


def test_ctrl_c_interrupts_a_study_and_it_resumes(tmp_path, hold):
    # Runs 0-3 (hold.at beyond t_end) run through; runs 4 and 5, one on each thread, hold until
    # the signal has come: runs 0-3 are exactly the finished ones.
    noise = PAPER.parent / "two_step_noise_fig7-10.json"
    graph = tmp_path / "noise.json"
    graph.write_text(json.dumps(hold.add_to(json.loads(noise.read_text()), at=1,
                                            source="source.y")))
    study = {"format": "blockflow-study/1", "graph": str(graph),
             "set": {"simulation.t_end": 30}, "grid": {"hold.at": [1000, 1]}, "replicates": 4,
             "seeds": ["noise.seed"]}
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", STUDY_SCRIPT, json.dumps(study), str(out),
                          FIXTURES], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "started"
    hold.wait(2, p)
    send_signal(p, signal.SIGINT)
    hold.release()
    stdout, err = p.communicate(timeout=300)  # a safety net: the study ends at once
    assert p.returncode == 3, err
    assert stdout.strip() == "KeyboardInterrupt"
    log = out / "runs.csv.partial"
    assert log.read_text().count("\n") == 1 + 4  # the header and runs 0-3
    assert not (out / "runs.csv").exists()
    st = blockflow.study(study, jobs=2, out=out, resume=True, plugin_path=FIXTURES)
    assert st.status == "completed" and st.done == 8
    assert st.resumed == 4
    assert st.runs["run"].tolist() == list(range(8))
    whole = blockflow.study(study, jobs=2, out=tmp_path / "whole", plugin_path=FIXTURES)
    assert (out / "runs.csv").read_bytes() == (tmp_path / "whole" / "runs.csv").read_bytes()
