"""blockflow: run block-diagram graphs and studies from Python, results as NumPy arrays.

    import blockflow
    run = blockflow.run("graphs/paper/two_step_fig4-6.json", set={"noise.sigma": 0.001})
    run.metrics["metrics"]["elements"][1]["rmse"]     # what metrics.json holds
    est = run.sinks["sink"]                           # a structured array, one field per column
    est["t"], est["diff.stage2[1]"]

The engine is the one ``blockflow run`` uses: the same graphs, overrides, plugins, numbers and
errors. Runs release the GIL, so runs in several Python threads use several cores; Ctrl-C stops
the runs under way, keeps their partial outputs and raises KeyboardInterrupt.
See docs/python.md.
"""

from __future__ import annotations

import csv
import operator
import os
import tempfile
from collections.abc import Mapping
from typing import Any, Iterator, Optional, Sequence, Union

import numpy as np

from . import _core
from .errors import Error, GraphError, RunError

__version__: str = _core.__version__
__all__ = [
    "Error",
    "GraphError",
    "Run",
    "RunError",
    "Study",
    "blocks",
    "dot",
    "run",
    "study",
    "validate",
]

PathLike = Union[str, "os.PathLike[str]"]
Graph = Union[PathLike, Mapping[str, Any]]
Overrides = Optional[Mapping[str, Any]]
PluginPath = Optional[Union[PathLike, Sequence[PathLike]]]


def _graph_arg(graph: Graph) -> Any:
    # A mapping other than a dict (an OrderedDict is one) goes as a dict.
    return dict(graph) if isinstance(graph, Mapping) and not isinstance(graph, dict) else graph


def _set_arg(set: Overrides) -> Optional[dict]:
    return None if set is None else dict(set)


def _structured(names: Sequence[str], table: np.ndarray) -> np.ndarray:
    """A (rows, columns) float64 table as records of one float64 field per column (a view)."""
    seen: dict[str, int] = {}
    fields = []
    for name in names:
        seen[name] = seen.get(name, 0) + 1
        fields.append(name if seen[name] == 1 else f"{name}:{seen[name]}")
    dtype = np.dtype([(f, "<f8") for f in fields])
    table = np.ascontiguousarray(table, dtype="<f8").reshape(-1, len(fields))
    return table.view(dtype).reshape(-1)


def _read_recording(path: str, sink_type: str) -> np.ndarray:
    """A sink's file as records: numpy.load for npy_sink's, csv_sink's numbers parsed once."""
    if sink_type == "npy_sink":
        with open(path, "rb") as f:  # any name: np.load goes by the name's suffix
            return np.load(f, max_header_size=1 << 30)
    with open(path, newline="") as f:
        names = next(csv.reader([f.readline()]))
        table = np.loadtxt(f, delimiter=",", dtype="<f8", ndmin=2)
    return _structured(names, table.reshape(-1, len(names)))


class _Sinks(Mapping):
    """Every sink's recording by block id, as a structured array. Those kept in memory are
    there already; those written to files are read on first use, and then kept."""

    def __init__(self, arrays: dict, files: dict, types: dict):
        self._arrays = dict(arrays)
        self._files = {k: v[0] for k, v in files.items() if k not in arrays and v}
        self._types = dict(types)

    def __getitem__(self, key: str) -> np.ndarray:
        if key not in self._arrays:
            if key not in self._files:
                raise KeyError(key)
            self._arrays[key] = _read_recording(self._files[key], self._types[key])
        return self._arrays[key]

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._arrays) + [k for k in self._files if k not in self._arrays])

    def __len__(self) -> int:
        return len(set(self._arrays) | set(self._files))

    def __repr__(self) -> str:
        return f"<sinks {list(self)}>"


class Run:
    """What one run gave.

    Attributes:
        status: "completed", or "interrupted" (Ctrl-C in another thread; the arrays and files
            then hold what was recorded until then).
        steps: major steps taken.
        t_final: the simulated time reached.
        seconds: the run's wall-clock time (the build not included; see build_seconds).
        build_seconds: parsing, building and checking the diagram.
        metrics: every metrics block's report by block id, as metrics.json holds it.
        sinks: every sink's recording by block id (csv_sink, npy_sink, memory_sink), a NumPy
            structured array whose fields are the CSV's column names ("t", "diff.stage2[0]").
        files: the files written (with ``out``), metrics.json among them.
        out: the output folder, or None when nothing was written.
        solver: the solver that ran.
    """

    def __init__(self, r: dict):
        self.status: str = r["status"]
        self.steps: int = r["steps"]
        self.t_final: float = r["t_final"]
        self.seconds: float = r["seconds"]
        self.build_seconds: float = r["build_seconds"]
        self.metrics: dict = r["metrics"]
        self.sinks: Mapping[str, np.ndarray] = _Sinks(r["sinks"], r["sink_files"],
                                                      r["sink_types"])
        self.files: list[str] = r["files"]
        self.out: Optional[str] = r["out"]
        self.solver: str = r["solver"]

    def __repr__(self) -> str:
        return (f"<blockflow.Run {self.status}: {self.steps} steps of {self.solver} to "
                f"t = {self.t_final:g} in {self.seconds:.3g} s, sinks {list(self.sinks)}>")


def run(graph: Graph, set: Overrides = None, out: Optional[PathLike] = None,
        plugin_path: PluginPath = None, solver: Optional[str] = None) -> Run:
    """Builds and runs a graph, as ``blockflow run`` does.

    Args:
        graph: a graph file (format blockflow-graph/1), or a dict in that format.
        set: overrides, {key: value} with the keys and JSON values of ``--set``:
            ``{"diff.R": 20, "simulation.t_end": 5, "delay.delay": 0.3}``.
        out: None: nothing is written, every sink keeps its rows in memory and ``Run.sinks``
            hands them over without a copy. A folder: the sinks' files and metrics.json are
            written there as ``blockflow run --out DIR --no-plots`` writes them, and
            ``Run.sinks`` reads them on first use.
        plugin_path: a folder, or folders, to load plugins from before BLOCKFLOW_PLUGIN_PATH and
            the installed plugins (``--plugin-path``).
        solver: the solver, in place of the graph's ``simulation.solver`` ("rk4", "euler", ...).

    Returns:
        a Run with the status, steps, timings, metrics and the sinks' recordings.

    Raises:
        GraphError: the graph, an override or a parameter is bad (the CLI's exit status 2).
        RunError: the run failed or diverged (exit status 1); ``e.block`` names the block.
        KeyboardInterrupt: Ctrl-C stopped the run; with ``out`` its files stay as .partial.
    """
    return Run(_core.run(_graph_arg(graph), _set_arg(set),
                         None if out is None else os.fspath(out), plugin_path, solver))


def validate(graph: Graph, set: Overrides = None, plugin_path: PluginPath = None,
             solver: Optional[str] = None) -> dict:
    """Checks a graph without running it, as ``blockflow validate`` does.

    Returns a dict: ``blocks``, ``states``, ``steps``, ``solver`` and ``schedule`` (the block ids
    in evaluation order). Raises GraphError (a ValueError) with ``file``, ``pointer`` and
    ``message``, whose text is the CLI's line.
    """
    return _core.validate(_graph_arg(graph), _set_arg(set), plugin_path, solver)


def dot(graph: Graph, set: Overrides = None, plugin_path: PluginPath = None) -> str:
    """The diagram as Graphviz DOT text, as ``blockflow dot`` prints it."""
    return _core.dot(_graph_arg(graph), _set_arg(set), plugin_path)


def blocks(plugin_path: PluginPath = None) -> list[dict]:
    """Every block type, as ``blockflow blocks`` lists them: dicts with ``name``, ``origin``
    ("built-in" or the plugin file), ``doc``, ``inputs`` and ``outputs`` (``name``, ``width``,
    ``doc``, ``feedthrough``) and ``params`` (``name``, ``default``, ``required``, ``doc``)."""
    return _core.blocks(plugin_path)


def _read_table(path: str) -> np.ndarray:
    """A study's CSV (runs.csv, summary.csv, minimize.csv) as a structured array: a column of
    whole numbers as int64, of numbers as float64 (empty fields NaN), status, error and anything
    else as text."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    names, body = rows[0], rows[1:]
    columns = []
    for k, name in enumerate(names):
        texts = [row[k] for row in body]
        columns.append(np.array(texts, dtype=str) if name in _TEXT_COLUMNS else _column(texts))
    if not names:
        return np.zeros(0)
    dtype = [(n, c.dtype) for n, c in zip(names, columns)]
    out = np.empty(len(body), dtype=dtype)
    for n, c in zip(names, columns):
        out[n] = c
    return out


# runs.csv's columns of text, whatever they hold (an empty error is no number).
_TEXT_COLUMNS = {"status", "error"}


def _column(texts: list[str]) -> np.ndarray:
    def whole(s: str) -> bool:
        return s.lstrip("-").isdigit()

    if texts and all(whole(s) for s in texts):
        return np.array([int(s) for s in texts], dtype=np.int64)
    try:
        return np.array([float(s) if s else np.nan for s in texts], dtype=np.float64)
    except ValueError:
        return np.array(texts, dtype=str)


class Study:
    """What a study gave (docs/study-format.md).

    Attributes:
        status: "completed", "failed" (some runs failed: see ``runs["status"]``), or
            "interrupted" (Ctrl-C while the study ran in a thread other than the main one:
            ``runs`` holds the finished runs, in run order, and ``summary`` is empty).
        runs: runs.csv as a structured array: run, point, replicate, the varied and seeded keys,
            status, steps, one field per metric (``metrics.diff.stage2[1].rmse``), error.
        summary: summary.csv: per point its keys, n, and for every metric ``<metric>.mean``,
            ``.std``, ``.ci95_low``, ``.ci95_high``.
        minimize: minimize.csv for a tuning study (the argmin, minimum, evaluations and
            converged, "true" or "false", per point), else None.
        info: study.json (what was run, seeds, timings).
        done, failed, seconds: runs done and failed, wall-clock time.
        resumed: runs kept from an earlier runs.csv.partial (resume=True).
        out: the output folder, or None when it was a temporary one.
    """

    def __init__(self, r: dict, keep: bool):
        import json

        d = r["out"]
        self.status: str = r["status"]
        self.done: int = r["done"]
        self.failed: int = r["failed"]
        self.seconds: float = r["seconds"]
        self.resumed: int = r["resumed"]
        self.out: Optional[str] = d if keep else None
        self.minimize: Optional[np.ndarray] = None
        self.info: Optional[dict] = None
        if self.status == "interrupted":  # only the log of the finished runs is there
            runs = _read_table(os.path.join(d, "runs.csv.partial"))
            self.runs: np.ndarray = np.sort(runs, order="run") if len(runs) else runs
            self.summary: np.ndarray = np.zeros(0)
            return
        self.runs = _read_table(os.path.join(d, "runs.csv"))
        self.summary = _read_table(os.path.join(d, "summary.csv"))
        m = os.path.join(d, "minimize.csv")
        self.minimize = _read_table(m) if os.path.exists(m) else None
        with open(os.path.join(d, "study.json")) as f:
            self.info = json.load(f)

    def __repr__(self) -> str:
        return (f"<blockflow.Study {self.status}: {self.done} runs, {self.failed} failed, "
                f"{len(self.summary)} summary rows in {self.seconds:.3g} s>")


def study(study: Union[PathLike, Mapping[str, Any]], jobs: Optional[int] = None,
          out: Optional[PathLike] = None, resume: bool = False,
          plugin_path: PluginPath = None) -> Study:
    """Runs a study (format blockflow-study/1), as ``blockflow study`` does.

    Args:
        study: a study file, or a dict in that format (its ``graph`` then relative to the
            working folder).
        jobs: runs at once, one thread each (default: one per core).
        out: the folder for runs.csv, summary.csv and study.json; None: a temporary folder,
            removed once they are read.
        resume: keep the finished runs of an interrupted study in ``out``, run the rest.
        plugin_path: as for run().

    Returns a Study; its files are byte-identical to the CLI's. The study's figures ("plots")
    are drawn by the CLI only.

    Raises GraphError for a bad study (before any run), RunError when its files cannot be
    written, KeyboardInterrupt on Ctrl-C: with ``out`` the finished runs stay in
    runs.csv.partial, for ``resume=True``; with a temporary folder they are gone.
    """
    s = _graph_arg(study)
    if jobs is not None:
        jobs = operator.index(jobs)  # a TypeError for what is no whole number
        if jobs < 1:
            raise ValueError(f"jobs must be at least 1, got {jobs}")
    if out is not None:
        return Study(_core.study(s, jobs, os.fspath(out), resume, plugin_path), keep=True)
    with tempfile.TemporaryDirectory(prefix="blockflow-study-") as d:
        return Study(_core.study(s, jobs, d, resume, plugin_path), keep=False)
