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
import io
import os
import re
import shutil
import tempfile
import threading
import warnings
import weakref
from collections.abc import Iterable, Mapping
from typing import Any, Iterator, Optional, Sequence, Union

import numpy as np

from . import _core, _html
from .errors import AccuracyWarning, Error, GraphError, RunError

__version__: str = _core.__version__
__all__ = [
    "AccuracyWarning",
    "Error",
    "GraphError",
    "Diagram",
    "Run",
    "RunError",
    "Study",
    "blocks",
    "diagram",
    "dot",
    "run",
    "study",
    "validate",
]

PathLike = Union[str, "os.PathLike[str]"]
Graph = Union[PathLike, Mapping[str, Any]]
Overrides = Optional[Mapping[str, Any]]
PluginPath = Optional[Union[PathLike, Sequence[PathLike]]]


# ---- Arguments: each wrong type a TypeError, each wrong value a ValueError, before the engine --

def _type(value: Any) -> str:
    return type(value).__name__


def _path(value: Any, name: str) -> bytes:
    """A path argument (str, bytes or os.PathLike) as the bytes the OS takes."""
    try:
        p = os.fspath(value)
    except TypeError:
        raise TypeError(f"{name}: must be a path (str, bytes or os.PathLike), got {_type(value)}") \
            from None
    if not p:
        raise ValueError(f"{name}: must not be empty")
    b = os.fsencode(p)
    if b"\0" in b:
        raise ValueError(f"{name}: must not hold a NUL character")
    return b


def _is_path(value: Any) -> bool:
    return isinstance(value, (str, bytes, os.PathLike))


# The engine's limit (runtime/src/graph.cpp): a value nested deeper is refused there too.
_MAX_DEPTH = 256


def _json(value: Any, where: str, depth: int = 0) -> Any:
    """`value` as plain JSON data (dict, list, str, int, float, bool, None) for the engine.
    numpy's scalars and arrays become Python's; a tuple a list. What JSON cannot hold -- a key
    that is no str, NaN, infinity, any other type -- is a TypeError or ValueError naming where
    it is."""
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)  # a whole number beyond a double is the engine's to refuse, as --set
    if isinstance(value, (float, np.floating)):
        if not np.isfinite(value):
            raise ValueError(f"{where}: {float(value)!r} is no JSON number")
        return float(value)
    if depth >= _MAX_DEPTH:
        raise ValueError(f"{where}: the value is nested deeper than {_MAX_DEPTH} arrays and "
                         "objects")
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise TypeError(f"{where}: keys must be str, got {k!r} ({_type(k)})")
            out[k] = _json(v, f"{where}/{k.replace('~', '~0').replace('/', '~1')}", depth + 1)
        return out
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [_json(v, f"{where}/{i}", depth + 1) for i, v in enumerate(value)]
    raise TypeError(f"{where}: must be a JSON value (None, bool, int, float, str, list or dict), "
                    f"got {_type(value)}")


def _document_arg(doc: Any, name: str) -> Any:
    """A graph or study argument: a file's path (as bytes) or a mapping (as plain JSON)."""
    if isinstance(doc, Mapping):
        return _json(doc, name)
    if not _is_path(doc):
        raise TypeError(f"{name}: must be a file's path (str, bytes or os.PathLike) or a dict, "
                        f"got {_type(doc)}")
    return _path(doc, name)


def _set_arg(set: Overrides) -> Optional[dict]:
    if set is None:
        return None
    if not isinstance(set, Mapping):
        raise TypeError(f"set: must be a dict of key -> value, got {_type(set)}")
    out = {}
    for key, value in set.items():
        if not isinstance(key, str):
            raise TypeError(f"set: keys must be str such as \"diff.R\", got {key!r} ({_type(key)})")
        if "=" in key:  # --set KEY=VALUE would split it there
            raise ValueError(f"set: key {key!r}: KEY must be <block id>.<param> or "
                             "simulation.<key>, without '='")
        out[key] = _json(value, f"set[{key!r}]")
    return out


def _solver_arg(solver: Optional[str]) -> Optional[str]:
    if solver is not None and not isinstance(solver, str):
        raise TypeError(f"solver: must be a str such as \"rk4\", got {_type(solver)}")
    return solver


def _plugin_path_arg(plugin_path: PluginPath) -> Optional[list]:
    """None, or the folders as a list of paths: one path is a list of one."""
    if plugin_path is None:
        return None
    if _is_path(plugin_path):
        return [_path(plugin_path, "plugin_path")]
    if isinstance(plugin_path, Mapping) or not isinstance(plugin_path, Iterable):
        raise TypeError("plugin_path: must be a folder (str, bytes or os.PathLike) or a list of "
                        f"folders, got {_type(plugin_path)}")
    return [_path(p, f"plugin_path[{i}]") for i, p in enumerate(plugin_path)]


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


def _read_recording(f: io.BufferedIOBase, sink_type: str) -> np.ndarray:
    """A sink's file, open, as records: numpy.load for npy_sink's, csv_sink's numbers parsed
    once."""
    f.seek(0)
    if sink_type == "npy_sink":  # any name: the sink's type says what the file holds
        return np.load(f, max_header_size=1 << 30)
    text = io.TextIOWrapper(f, encoding="utf-8", newline="")
    try:
        names = next(csv.reader([text.readline()]))
        table = np.loadtxt(text, delimiter=",", dtype="<f8", ndmin=2)
    finally:
        text.detach()  # f stays open; its owner closes it
    return _structured(names, table.reshape(-1, len(names)))


class _Sinks(Mapping):
    """Every sink's recording by block id, as a structured array. Those kept in memory are
    there already. A file a sink wrote was opened as the run ended, while the run still held
    its folder: a later run into the folder replaces the file by another, and this one stays as
    it was. It is read from that descriptor on first use (or when _Pinned needs the descriptor
    back), then closed and the array kept."""

    def __init__(self, arrays: dict, data: dict, types: dict):
        self._arrays = dict(arrays)
        self._data = {k: v for k, v in data.items() if k not in arrays}
        self._ids = [k for k in types if k in self._arrays or k in self._data]
        self._types = dict(types)
        self._lock = threading.Lock()  # one read of a file, whichever thread asks
        _pinned.add(self, [k for k, v in self._data.items() if not isinstance(v, str)])

    def __getitem__(self, key: str) -> np.ndarray:
        with self._lock:
            if key not in self._arrays:
                if key not in self._data:
                    raise KeyError(key)
                self._load(key)
            return self._arrays[key]

    def _load(self, key: str) -> None:
        """Reads a file still open (self._lock held)."""
        f = self._data[key]
        if isinstance(f, str):  # the file could not be opened as the run ended
            raise RunError(f)
        self._arrays[key] = _read_recording(f, self._types[key])
        del self._data[key]
        f.close()
        _pinned.forget(self, key)

    def _release(self, key: str) -> None:
        """Reads a file now, if it is still open, to give its descriptor back."""
        with self._lock:
            if key in self._data and key not in self._arrays:
                self._load(key)

    def __iter__(self) -> Iterator[str]:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)

    def __repr__(self) -> str:
        return f"<sinks {list(self)}>"


class _Pinned:
    """The files that Runs keep open, oldest first, at most `limit` of them: a process has
    descriptors for about a thousand files, and a run needs some of its own. Past the limit the
    oldest is read into its array (from its descriptor: its own run's rows still) and closed."""

    def __init__(self, limit: int):
        self._limit = limit
        self._open: dict = {}  # (id(sinks), key) -> weak reference to the sinks; oldest first
        self._lock = threading.RLock()  # taken while a sinks' lock is held, never the reverse

    def add(self, sinks: _Sinks, keys: list) -> None:
        if not keys:
            return
        tag = id(sinks)

        def gone(_: Any) -> None:  # the Run is collected: its files closed with it
            with self._lock:
                for k in keys:
                    self._open.pop((tag, k), None)

        ref = weakref.ref(sinks, gone)
        with self._lock:
            for k in keys:
                self._open[(tag, k)] = ref
            over = []
            while len(self._open) > self._limit:
                oldest = next(iter(self._open))
                over.append((self._open.pop(oldest), oldest[1]))
        for r, k in over:
            if (owner := r()) is not None:
                try:
                    owner._release(k)
                except Exception:  # that Run's sinks[k] raises it again, not this run
                    pass

    def forget(self, sinks: _Sinks, key: str) -> None:
        with self._lock:
            self._open.pop((id(sinks), key), None)


_pinned = _Pinned(64)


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
        accuracy: what the solver did and how accurate it says the run is, as ``blockflow run
            --json`` reports it: steps, rejected_steps, evaluations, jacobians, error_estimate
            (the achieved tolerance of rk45 and bdf; the estimated global error relative to the
            state's scale of rk4 and euler), worst_block and worst_state.
        warning: the line that says a fixed-step run may be inaccurate, or None (also issued
            as a ``blockflow.AccuracyWarning``).
    """

    def __init__(self, r: dict):
        self.status: str = r["status"]
        self.steps: int = r["steps"]
        self.t_final: float = r["t_final"]
        self.seconds: float = r["seconds"]
        self.build_seconds: float = r["build_seconds"]
        self.metrics: dict = r["metrics"]
        self.sinks: Mapping[str, np.ndarray] = _Sinks(r["sinks"], r["sink_data"],
                                                      r["sink_types"])
        self.files: list[str] = r["files"]
        self.out: Optional[str] = r["out"]
        self.solver: str = r["solver"]
        self.accuracy: dict = r["accuracy"]
        self.warning: Optional[str] = r["warning"]
        if self.warning is not None:
            warnings.warn(self.warning, AccuracyWarning, stacklevel=3)

    def _repr_html_(self) -> str:
        """In Jupyter: the summary, the metrics tables and a small plot of the first sink."""
        return _html.run_html(self)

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
            ``Run.sinks`` reads them on first use: this run's files, even when a later run
            into the same folder has replaced them.
        plugin_path: a folder, or folders, to load plugins from before BLOCKFLOW_PLUGIN_PATH and
            the installed plugins (``--plugin-path``).
        solver: the solver, in place of the graph's ``simulation.solver`` ("rk4", "euler", ...).

    Returns:
        a Run with the status, steps, timings, metrics and the sinks' recordings.

    Raises:
        TypeError, ValueError: an argument of the wrong type, or an empty path.
        GraphError: the graph, an override or a parameter is bad (the CLI's exit status 2).
        RunError: the run failed or diverged (exit status 1); ``e.block`` names the block.
        KeyboardInterrupt: Ctrl-C stopped the run; with ``out`` its files stay as .partial.
    """
    return Run(_core.run(_document_arg(graph, "graph"), _set_arg(set),
                         None if out is None else _path(out, "out"),
                         _plugin_path_arg(plugin_path), _solver_arg(solver)))


def validate(graph: Graph, set: Overrides = None, plugin_path: PluginPath = None,
             solver: Optional[str] = None) -> dict:
    """Checks a graph without running it, as ``blockflow validate`` does.

    Returns a dict: ``blocks``, ``states``, ``steps``, ``solver`` and ``schedule`` (the block ids
    in evaluation order). Raises GraphError (a ValueError) with ``file``, ``pointer`` and
    ``message``, whose text is the CLI's line.
    """
    return _core.validate(_document_arg(graph, "graph"), _set_arg(set),
                          _plugin_path_arg(plugin_path), _solver_arg(solver))


def dot(graph: Graph, set: Overrides = None, plugin_path: PluginPath = None) -> str:
    """The diagram as Graphviz DOT text, as ``blockflow dot`` prints it."""
    return _core.dot(_document_arg(graph, "graph"), _set_arg(set), _plugin_path_arg(plugin_path))


class Diagram:
    """A graph's diagram: ``dot`` is its Graphviz DOT text (``blockflow dot``); in Jupyter it
    shows as the SVG picture that Graphviz's ``dot`` draws (the text where there is no dot)."""

    def __init__(self, dot_text: str):
        self.dot: str = dot_text

    def svg(self) -> Optional[str]:
        """The picture as SVG text; None without Graphviz's ``dot`` on PATH."""
        return _html.diagram_svg(self.dot, shutil.which("dot"))

    def _repr_svg_(self) -> Optional[str]:
        return self.svg()

    def __repr__(self) -> str:
        return self.dot


def diagram(graph: Graph, set: Overrides = None, plugin_path: PluginPath = None) -> Diagram:
    """The graph's diagram (built and checked as ``blockflow dot`` builds it), which shows
    itself in Jupyter as a picture."""
    return Diagram(dot(graph, set, plugin_path))


def blocks(plugin_path: PluginPath = None) -> list[dict]:
    """Every block type, as ``blockflow blocks`` lists them: dicts with ``name``, ``origin``
    ("built-in" or the plugin file), ``doc``, ``inputs`` and ``outputs`` (``name``, ``width``,
    ``doc``, ``feedthrough``) and ``params`` (``name``, ``default``, ``required``, ``doc``, and ``type``: the declared type and
    limits, as "number > 0" or "integer in [1, 64]", "" for a value the block checks itself)."""
    return _core.blocks(_plugin_path_arg(plugin_path))


def _read_table(path: str, text_keys: Sequence[str] = ()) -> np.ndarray:
    """A study's CSV (runs.csv, summary.csv, minimize.csv) as a structured array: a column of
    whole numbers as int64 (uint64, or Python ints, for those beyond), of numbers as float64
    (empty fields NaN); status, error, the keys given values other than numbers (`text_keys`)
    and anything else as text."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    names, body = rows[0], rows[1:]
    text = _TEXT_COLUMNS | set(text_keys)
    columns = []
    for k, name in enumerate(names):
        texts = [row[k] for row in body]
        columns.append(np.array(texts, dtype=str) if name in text else _column(texts))
    if not names:
        return np.zeros(0)
    dtype = [(n, c.dtype) for n, c in zip(names, columns)]
    out = np.empty(len(body), dtype=dtype)
    for n, c in zip(names, columns):
        out[n] = c
    return out


# runs.csv's columns of text, whatever they hold (an empty error is no number).
_TEXT_COLUMNS = {"status", "error"}


_WHOLE = re.compile(r"-?[0-9]+")


def _column(texts: list[str]) -> np.ndarray:
    if texts and all(_WHOLE.fullmatch(s) for s in texts):
        values = [int(s) for s in texts]
        lo, hi = min(values), max(values)
        for dtype in (np.int64, np.uint64):
            if np.iinfo(dtype).min <= lo and hi <= np.iinfo(dtype).max:
                return np.array(values, dtype=dtype)
        return np.array(values, dtype=object)  # exact: no 64-bit type holds them all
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
        out: the output folder; None when it was a temporary one, removed, since the Study
            holds all it had. (A temporary folder that holds more, the runs' own files of
            ``keep_outputs``, is kept, and ``out`` names it.)
    """

    def __init__(self, r: dict, out: Optional[str]):
        import json

        d = r["out"]
        keys = r["text_keys"]
        self.status: str = r["status"]
        self.done: int = r["done"]
        self.failed: int = r["failed"]
        self.seconds: float = r["seconds"]
        self.resumed: int = r["resumed"]
        self.out: Optional[str] = out
        self.minimize: Optional[np.ndarray] = None
        self.info: Optional[dict] = None
        self.summary: np.ndarray = np.zeros(0)
        if self.status == "interrupted":  # only the log of the finished runs is there
            log = os.path.join(d, "runs.csv.partial")
            runs = _read_table(log, keys) if r["checked"] else np.zeros(0)
            self.runs: np.ndarray = np.sort(runs, order="run") if len(runs) else runs
            return
        self.runs = _read_table(os.path.join(d, "runs.csv"), keys)
        self.summary = _read_table(os.path.join(d, "summary.csv"), keys)
        m = os.path.join(d, "minimize.csv")
        self.minimize = _read_table(m, keys) if os.path.exists(m) else None
        with open(os.path.join(d, "study.json"), encoding="utf-8") as f:
            self.info = json.load(f)

    def _repr_html_(self) -> str:
        """In Jupyter: the summary, its table (means with their 95% intervals) and a small plot
        of the first metric against the first key."""
        return _html.study_html(self)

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
            removed once they are read, unless it holds what the Study does not (the runs'
            files, with ``keep_outputs``; the finished runs of an interrupted study; the files
            that could not be read): it then stays, and ``Study.out`` or the exception's note
            names it.
        resume: keep the finished runs of an interrupted study in ``out``, run the rest; a
            changed study, graph or plugin is refused (GraphError naming what changed).
        plugin_path: as for run().

    Returns a Study; its files are byte-identical to the CLI's. The study's figures ("plots")
    are drawn by the CLI only.

    Raises TypeError or ValueError for an argument of the wrong type or value, GraphError for a
    bad study or output folder (before any run), RunError when its files cannot be written or
    its threads cannot be started, KeyboardInterrupt on Ctrl-C, during the check of the study
    too: the finished runs stay in runs.csv.partial, for ``resume=True``.
    """
    s = _document_arg(study, "study")
    if jobs is not None:
        if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)):
            raise TypeError(f"jobs: must be a whole number of threads, got {_type(jobs)}")
        jobs = int(jobs)
        if not 1 <= jobs <= _MAX_JOBS:
            raise ValueError(f"jobs: must be a whole number from 1 to {_MAX_JOBS}, got {jobs}")
    if not isinstance(resume, (bool, np.bool_)):
        raise TypeError(f"resume: must be True or False, got {_type(resume)}")
    plugins = _plugin_path_arg(plugin_path)
    if out is not None:
        d = _path(out, "out")
        return Study(_core.study(s, jobs, d, bool(resume), plugins), os.fsdecode(d))
    if resume:
        raise ValueError("resume: needs out, the folder of the study to resume")
    d = tempfile.mkdtemp(prefix="blockflow-study-")
    try:
        st = Study(_core.study(s, jobs, d, False, plugins), None)
    except BaseException as e:
        if _holds_results(d):
            e.add_note(f"the study's files so far are kept in {d}"
                       + (f" (study(..., out={d!r}, resume=True) runs the rest)"
                          if os.path.exists(os.path.join(d, "runs.csv.partial")) else ""))
        else:
            shutil.rmtree(d, ignore_errors=True)
        raise
    if _holds_results(d, read=_STUDY_FILES):
        st.out = d
    else:
        shutil.rmtree(d, ignore_errors=True)
    return st


_MAX_JOBS = 2**64 - 1  # a size_t
# What a Study reads of its folder, and the folder's lock.
_STUDY_FILES = {"runs.csv", "summary.csv", "minimize.csv", "study.json", ".blockflow.lock"}


def _holds_results(d: str, read: Iterable[str] = (".blockflow.lock",)) -> bool:
    """Whether a study's temporary folder holds files other than `read`: what would be lost
    with it. Of the .partial files only runs.csv.partial counts, when it logs a finished run
    (resume=True reads it; the others are the runner's own)."""
    for name in os.listdir(d):
        if name in read or (name.endswith(".partial") and name != "runs.csv.partial"):
            continue
        if name == "runs.csv.partial":
            with open(os.path.join(d, name), "rb") as f:
                if not (f.readline() and f.readline()):  # the header alone
                    continue
        return True
    return False
