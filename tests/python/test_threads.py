# The GIL is released while a diagram runs: Python runs alongside, and runs in two threads take
# two cores. Ctrl-C stops a run cleanly, keeping its partial outputs.
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

import blockflow
from conftest import PAPER

LONG = {"simulation.t_end": 400}  # 3.2 million steps, about 0.3 s


def test_python_runs_while_a_diagram_runs():
    done = threading.Event()
    ticks = 0

    def work():
        blockflow.run(PAPER, set=LONG)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    assert ticks > 20  # the main thread kept running Python (the GIL was free)


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="needs two cores")
def test_two_threads_do_two_runs_in_clearly_less_time():
    # Both cores at once: the process's CPU time grows at about twice the wall clock while the
    # two runs go. Less than twice as fast, since this shared host's two cores slow each other
    # down (a study of the same two runs on 2 threads gains about as much).
    def sequential():
        t0 = time.perf_counter()
        blockflow.run(PAPER, set=LONG)
        blockflow.run(PAPER, set=LONG)
        return time.perf_counter() - t0

    def parallel():
        cpu, t0 = time.process_time(), time.perf_counter()
        threads = [threading.Thread(target=blockflow.run, args=(PAPER,), kwargs={"set": LONG})
                   for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        wall = time.perf_counter() - t0
        return wall, (time.process_time() - cpu) / wall

    blockflow.run(PAPER, set={"simulation.t_end": 1, "metrics.t_from": 0})  # plugins loaded
    one = min(sequential() for _ in range(3))
    two, cores = min(parallel() for _ in range(3))
    assert cores > 1.6, f"{cores:.2f} cores busy while 2 threads ran"
    assert two < 0.9 * one, f"2 threads {two:.3f} s, 1 thread {one:.3f} s"


SCRIPT = """
import sys, blockflow
print("started", flush=True)
try:
    blockflow.run(sys.argv[1], set={"simulation.t_end": 100000}, out=sys.argv[2])
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
    sys.exit(3)
"""


def test_ctrl_c_interrupts_a_run_and_keeps_its_partial_outputs(tmp_path):
    p = subprocess.Popen([sys.executable, "-c", SCRIPT, str(PAPER), str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ))
    assert p.stdout.readline().strip() == "started"
    # the run is under way once its .partial is there
    for _ in range(500):
        if (tmp_path / "two_step_fig4-6.csv.partial").exists():
            break
        time.sleep(0.01)
    time.sleep(0.2)
    t0 = time.perf_counter()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert time.perf_counter() - t0 < 5
    assert p.returncode == 3, err
    assert out.strip() == "KeyboardInterrupt"
    partial = tmp_path / "two_step_fig4-6.csv.partial"
    rows = partial.read_text().splitlines()
    assert rows[0].startswith("t,") and len(rows) > 2
    assert rows[-1].count(",") == rows[0].count(",")  # whole rows
    assert (tmp_path / "metrics.json.partial").exists()
    assert not (tmp_path / "two_step_fig4-6.csv").exists()


def test_python_handles_sigint_again_after_a_run():
    blockflow.run(PAPER, set={"simulation.t_end": 1, "metrics.t_from": 0})
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)


STUDY_SCRIPT = """
import sys, blockflow
study = {"format": "blockflow-study/1", "graph": sys.argv[1],
         "set": {"simulation.t_end": 30}, "grid": {"diff.R": [6, 20]}, "replicates": 400,
         "seeds": ["noise.seed"]}
print("started", flush=True)
try:
    blockflow.study(study, jobs=2, out=sys.argv[2])
except KeyboardInterrupt:
    print("KeyboardInterrupt", flush=True)
    sys.exit(3)
"""


def test_ctrl_c_interrupts_a_study_and_it_resumes(tmp_path):
    noise = PAPER.parent / "two_step_noise_fig7-10.json"
    p = subprocess.Popen([sys.executable, "-c", STUDY_SCRIPT, str(noise), str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "started"
    log = tmp_path / "runs.csv.partial"
    for _ in range(1000):  # a few runs finished
        if log.exists() and log.read_text().count("\n") > 3:
            break
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=30)
    assert p.returncode == 3, err
    assert out.strip() == "KeyboardInterrupt"
    kept = log.read_text().count("\n") - 1
    assert kept >= 3
    assert not (tmp_path / "runs.csv").exists()
    study = {"format": "blockflow-study/1", "graph": str(noise),
             "set": {"simulation.t_end": 30}, "grid": {"diff.R": [6, 20]}, "replicates": 400,
             "seeds": ["noise.seed"]}
    st = blockflow.study(study, jobs=2, out=tmp_path, resume=True)
    assert st.status == "completed" and st.done == 800
    assert st.resumed == kept
    assert st.runs["run"].tolist() == list(range(800))
