#!/usr/bin/env python3
"""A run from Python against the same run from the CLI (docs/python.md, bench/README.md).

    PYTHONPATH=build/python /usr/bin/python3 bench/python_run.py [--cli build/bin/blockflow]

Times the paper's section 4.2 graph (200 s, 1.6 million steps), best of --repeat:
- the CLI: `blockflow run --json`, its own build and run seconds (the process's start, and its
  plugins loaded once per process, left out), and the whole process;
- blockflow.run with out= (the same files written), and in memory (out=None): the whole call
  from Python, and the engine's run inside it;
- two in-memory runs on two Python threads against the same two one after the other, and the
  cores the process kept busy meanwhile (its CPU time over the wall clock): the GIL is released
  while a diagram runs. (tests/python/test_threads.py checks that two threads run at once and
  give the right numbers; how much faster they are is this row's.) Their ns/step is the two
  runs' time over the steps of one.
The targets: the whole Python call at most 1.05x the CLI's build + run, for the same files; two
threads at most 0.9x the time of one for two runs.
"""
import argparse
import json
import pathlib
import subprocess
import tempfile
import threading
import time

import blockflow

ROOT = pathlib.Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cli", default=str(ROOT / "build" / "bin" / "blockflow"))
    ap.add_argument("--graph", default=str(ROOT / "graphs" / "paper" / "two_step_fig4-6.json"))
    ap.add_argument("--t-end", type=float, default=200)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    sets = {"simulation.t_end": a.t_end}
    with tempfile.TemporaryDirectory() as d:
        cli_call, cli_run, cli_process = [], [], []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            p = subprocess.run([a.cli, "run", a.graph, "--out", f"{d}/cli", "--no-plots", "--json",
                                "--set", f"simulation.t_end={a.t_end}"],
                               capture_output=True, text=True, check=True)
            cli_process.append(time.perf_counter() - t0)
            j = json.loads(p.stdout)
            cli_call.append(j["timings"]["build_seconds"] + j["timings"]["run_seconds"])
            cli_run.append(j["timings"]["run_seconds"])
        blockflow.run(a.graph, set={"simulation.t_end": 1, "metrics.t_from": 0})  # plugins loaded
        py_files, py_files_run, py_memory, py_memory_run = [], [], [], []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            r = blockflow.run(a.graph, set=sets, out=f"{d}/py")
            py_files.append(time.perf_counter() - t0)
            py_files_run.append(r.seconds)
            t0 = time.perf_counter()
            r = blockflow.run(a.graph, set=sets)
            py_memory.append(time.perf_counter() - t0)
            py_memory_run.append(r.seconds)
            del r
        one_thread, two_threads, cores = [], [], []
        for _ in range(a.repeat):
            t0 = time.perf_counter()
            blockflow.run(a.graph, set=sets)
            blockflow.run(a.graph, set=sets)
            one_thread.append(time.perf_counter() - t0)
            cpu, t0 = time.process_time(), time.perf_counter()
            threads = [threading.Thread(target=blockflow.run, args=(a.graph,),
                                        kwargs={"set": sets}) for _ in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            two_threads.append(time.perf_counter() - t0)
            cores.append((time.process_time() - cpu) / two_threads[-1])
    steps = round(a.t_end / json.loads(pathlib.Path(a.graph).read_text())["simulation"]["dt"])
    rows = [
        ("CLI `blockflow run`: build + run (its own timings)", min(cli_call)),
        ("CLI: the run alone", min(cli_run)),
        ("CLI: the whole process", min(cli_process)),
        ("blockflow.run(out=DIR): the whole call", min(py_files)),
        ("blockflow.run(out=DIR): the run alone", min(py_files_run)),
        ("blockflow.run(): in memory, the whole call", min(py_memory)),
        ("blockflow.run(): the run alone", min(py_memory_run)),
        ("2 x blockflow.run() in memory, one after the other (both)", min(one_thread)),
        ("2 x blockflow.run() in memory, on 2 threads (both)", min(two_threads)),
    ]
    print(f"{pathlib.Path(a.graph).name}, t_end = {a.t_end:g} ({steps} steps), best of {a.repeat}")
    print("| what | ms | ns/step |\n|---|---|---|")
    for name, s in rows:
        print(f"| {name} | {s * 1e3:.2f} | {s / steps * 1e9:.1f} |")
    print(f"\nPython call / CLI build + run, the same files: {min(py_files) / min(cli_call):.3f}x"
          f" (target <= 1.05)")
    print(f"Python run / CLI run: {min(py_files_run) / min(cli_run):.3f}x")
    print(f"2 runs on 2 threads / one after the other: {min(two_threads) / min(one_thread):.3f}x"
          f" (target <= 0.9), {cores[two_threads.index(min(two_threads))]:.2f} cores busy")


if __name__ == "__main__":
    main()
