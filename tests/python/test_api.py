# blockflow.validate, blocks, dot, and errors as exceptions with their attributes (the CLI's
# lines and exit statuses, as Python exceptions).
import json
import os

import pytest

import blockflow
from conftest import FIXTURES, PAPER, run_cli


def test_validate_reports_the_build():
    v = blockflow.validate(PAPER)
    assert v["blocks"] == 6 and v["solver"] == "rk4" and v["steps"] == 160000
    assert set(v["schedule"]) == {"source", "delay", "diff", "truth", "sink", "metrics"}


@pytest.mark.parametrize("sets, pointer", [
    ({"diff.R": -1}, "/blocks/diff/params/R"),
    ({"diff.nope": 1}, ""),
    ({"nosuch.k": 1}, ""),
    ({"simulation.dt": 0}, "/simulation/dt"),
])
def test_graph_errors_carry_the_clis_line(cli, sets, pointer):
    args = [a for k, v in sets.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    p = run_cli(cli, "validate", PAPER, *args, check=False)
    assert p.returncode == 2
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.validate(PAPER, set=sets)
    assert isinstance(e.value, ValueError)
    # The same line, with the override named as each front end names its option.
    assert str(e.value) == p.stderr.strip().replace("--set ", "set ")
    if pointer:
        assert e.value.pointer == pointer
        assert e.value.file == str(PAPER)
        assert str(e.value) == f"{e.value.file}: {e.value.pointer}: {e.value.message}"
    with pytest.raises(blockflow.GraphError):
        blockflow.run(PAPER, set=sets)


def test_a_bad_dict_graph_names_the_dict():
    g = json.loads(PAPER.read_text())
    g["blocks"]["diff"]["params"]["delta"] = -1
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.run(g)
    assert e.value.file == "<dict>"
    assert e.value.pointer == "/blocks/diff/params/delta"


def test_a_missing_graph_file(tmp_path):
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.run(tmp_path / "none.json")
    assert "none.json" in str(e.value)


def test_a_value_that_is_no_json():
    with pytest.raises(ValueError):
        blockflow.run(PAPER, set={"diff.delta": float("nan")})


def test_a_missing_plugin_folder(tmp_path):
    with pytest.raises(blockflow.GraphError, match="no such folder"):
        blockflow.blocks(plugin_path=tmp_path / "nope")


def diverging_graph() -> dict:
    return {
        "format": "blockflow-graph/1",
        "simulation": {"t_start": 0, "t_end": 1, "dt": 0.01},
        "blocks": {"src": {"type": "sine", "params": {"amplitude": 1e308, "phase": 1}},
                   "big": {"type": "gain", "params": {"k": 10}},
                   "rec": {"type": "memory_sink"}},
        "connections": [{"from": "src.y", "to": "big.u"}, {"from": "big.y", "to": "rec.u"}],
    }


def test_divergence_raises_run_error_naming_the_block():
    with pytest.raises(blockflow.RunError) as e:
        blockflow.run(diverging_graph())
    assert e.value.block == "big"
    assert e.value.time == 0
    assert "diverged" in str(e.value)


def test_a_failing_plugin_block_raises_run_error(cli, tmp_path):
    g = {
        "format": "blockflow-graph/1",
        "simulation": {"t_start": 0, "t_end": 2, "dt": 0.01},
        "blocks": {"one": {"type": "constant", "params": {"value": 1}},
                   "bad": {"type": "throws_in_step", "params": {"at": 0.5}},
                   "rec": {"type": "csv_sink", "params": {"path": "rec.csv"}}},
        "connections": [{"from": "one.y", "to": "bad.u"}, {"from": "bad.y", "to": "rec.u"}],
    }
    with pytest.raises(blockflow.RunError) as e:
        blockflow.run(g, plugin_path=FIXTURES, out=tmp_path)
    assert e.value.block == "bad"
    assert e.value.time == pytest.approx(0.5, abs=0.011)
    assert "deliberate failure" in str(e.value)
    # the rows before the failure are kept, marked partial
    assert (tmp_path / "rec.csv.partial").exists() and not (tmp_path / "rec.csv").exists()
    path = tmp_path / "g.json"
    path.write_text(json.dumps(g))
    p = run_cli(cli, "run", path, "--plugin-path", FIXTURES, "--out", tmp_path / "cli",
                check=False)
    assert p.returncode == 1
    assert p.stderr.strip() == "blockflow: " + str(e.value)


def test_blocks_is_the_catalogue(cli):
    types = blockflow.blocks()
    names = [t["name"] for t in types]
    assert names == sorted(names)
    listed = run_cli(cli, "blocks").stdout
    for t in types:
        assert f"{t['name']}  ({t['origin']})" in listed
    diff = next(t for t in types if t["name"] == "two_step_differentiator")
    assert diff["origin"] != "built-in"
    params = {p["name"]: p for p in diff["params"]}
    assert params["order"]["default"] is not None or params["order"]["required"]
    assert params["order"]["type"] == "integer in [1, 12]"
    assert params["delta"]["type"] == "number > 0"
    assert params["delta_g"]["type"] == ""  # a number or an object: the block checks it
    assert [p["name"] for p in diff["inputs"]] == ["u"]
    assert "stage2" in [p["name"] for p in diff["outputs"]]


def test_dot_is_the_clis(cli):
    assert blockflow.dot(PAPER) == run_cli(cli, "dot", PAPER).stdout


def test_help_explains():
    assert "set" in blockflow.run.__doc__ and "GraphError" in blockflow.run.__doc__
    assert blockflow.__version__


def test_bad_jobs_is_an_error_not_a_crash():
    for jobs in (-1, "two"):
        with pytest.raises((TypeError, OverflowError, ValueError)):
            blockflow.study({"format": "blockflow-study/1", "graph": str(PAPER)}, jobs=jobs)


def test_threads_that_cannot_start_are_an_error_not_a_crash(tmp_path):
    # Under 1 GiB of address space 1000 threads of 8 MiB stacks cannot all start: the study
    # raises, and the interpreter lives on (in a child, so that the limit stays there).
    script = f"""
import resource, sys
import blockflow
study = {{"format": "blockflow-study/1", "graph": {str(PAPER)!r}, "replicates": 1000,
         "set": {{"simulation.t_end": 0.001, "metrics.t_from": 0}}}}
resource.setrlimit(resource.RLIMIT_STACK, (8 << 20, resource.RLIM_INFINITY))
resource.setrlimit(resource.RLIMIT_AS, (1 << 30, resource.RLIM_INFINITY))
try:
    blockflow.study(study, jobs=1000, out={str(tmp_path / "out")!r})
    print("completed")
except blockflow.Error as e:
    print("raised:", e)
"""
    import subprocess
    import sys
    p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    if "completed" in p.stdout:
        pytest.skip("every thread started")
    assert p.returncode == 0, p.stderr
    assert "raised: cannot start the study's 1000 threads" in p.stdout
    assert not any(f.name.endswith(".partial") for f in (tmp_path / "out").iterdir())


def test_validate_builds_as_the_cli_validate_and_a_run_in_memory_charges_its_recording(cli):
    # Every step of 2 days recorded: fine for a csv_sink writing a file, as the CLI says; in
    # memory the rows would need far more than the 1 GiB budget, and the run says so first.
    sets = {"simulation.t_end": 172800, "sink.every": 1}
    args = [a for k, v in sets.items() for a in ("--set", f"{k}={json.dumps(v)}")]
    run_cli(cli, "validate", PAPER, *args)
    blockflow.validate(PAPER, set=sets)
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.run(PAPER, set=sets)
    assert e.value.pointer == "/blocks/sink/params/every"
    assert "recording would need" in str(e.value)


STUDY = {"format": "blockflow-study/1", "graph": str(PAPER)}

# Every argument of every call, each of the wrong type or value: a TypeError or ValueError
# whose text names the argument, never an error of the binding or the JSON library.
BAD_ARGUMENTS = [
    (TypeError, "graph: must be a file's path", lambda: blockflow.run(3)),
    (ValueError, "graph: must not be empty", lambda: blockflow.validate("")),
    (ValueError, "graph: must not hold a NUL", lambda: blockflow.dot("a\0b.json")),
    (TypeError, "graph/blocks: keys must be str, got 1", lambda: blockflow.validate(
        {"format": "blockflow-graph/1", "blocks": {1: {}}})),
    (TypeError, "graph/x: must be a JSON value", lambda: blockflow.validate({"x": object()})),
    (TypeError, "set: must be a dict", lambda: blockflow.run(PAPER, set=[("diff.R", 2)])),
    (TypeError, r"set: keys must be str such as \"diff.R\", got 1 \(int\)",
     lambda: blockflow.validate(PAPER, set={1: 2})),
    (ValueError, "set: key 'sink.path=a': KEY must be", lambda: blockflow.validate(
        PAPER, set={"sink.path=a": "b.csv"})),
    (TypeError, r"set\['diff.R'\]/R0: must be a JSON value", lambda: blockflow.dot(
        PAPER, set={"diff.R": {"R0": {1, 2}}})),
    (TypeError, r"set\['diff.R'\]: keys must be str, got 1", lambda: blockflow.dot(
        PAPER, set={"diff.R": {1: 2}})),
    (ValueError, r"set\['diff.delta'\]: inf is no JSON number",
     lambda: blockflow.validate(PAPER, set={"diff.delta": float("inf")})),
    (ValueError, "nested deeper than 256", lambda: blockflow.validate(
        PAPER, set={"diff.R": __import__("functools").reduce(lambda v, _: [v], range(300), 1)})),
    (TypeError, r"solver: must be a str such as \"rk4\", got int",
     lambda: blockflow.validate(PAPER, solver=3)),
    (TypeError, "solver: must be a str", lambda: blockflow.run(PAPER, solver=b"rk4")),
    (TypeError, r"out: must be a path \(str, bytes or os.PathLike\), got int",
     lambda: blockflow.run(PAPER, out=3)),
    (ValueError, "out: must not be empty", lambda: blockflow.run(PAPER, out="")),
    (ValueError, "out: must not be empty", lambda: blockflow.study(STUDY, out="")),
    (TypeError, "plugin_path: must be a folder .* or a list of folders, got int",
     lambda: blockflow.blocks(plugin_path=3)),
    (TypeError, "plugin_path: must be a folder .* got dict",
     lambda: blockflow.blocks(plugin_path={"a": 1})),
    (TypeError, r"plugin_path\[1\]: must be a path", lambda: blockflow.validate(
        PAPER, plugin_path=[FIXTURES, 3])),
    (ValueError, r"plugin_path\[0\]: must not be empty", lambda: blockflow.dot(
        PAPER, plugin_path=[""])),
    (TypeError, "study: must be a file's path .* or a dict, got int", lambda: blockflow.study(5)),
    (TypeError, "jobs: must be a whole number of threads, got str",
     lambda: blockflow.study(STUDY, jobs="two")),
    (TypeError, "jobs: must be a whole number of threads, got float",
     lambda: blockflow.study(STUDY, jobs=2.0)),
    (TypeError, "jobs: must be a whole number of threads, got bool",
     lambda: blockflow.study(STUDY, jobs=True)),
    (ValueError, "jobs: must be a whole number from 1 to 18446744073709551615, got 0",
     lambda: blockflow.study(STUDY, jobs=0)),
    (ValueError, "jobs: must be a whole number from 1 to 18446744073709551615, got -1",
     lambda: blockflow.study(STUDY, jobs=-1)),
    (ValueError, "jobs: must be a whole number from 1 to 18446744073709551615, got 10{30}",
     lambda: blockflow.study(STUDY, jobs=10**30)),
    (TypeError, "resume: must be True or False, got str",
     lambda: blockflow.study(STUDY, resume="yes")),
    (ValueError, "resume: needs out", lambda: blockflow.study(STUDY, resume=True)),
]


@pytest.mark.parametrize("kind, message, call", BAD_ARGUMENTS)
def test_a_bad_argument_is_a_type_or_value_error_naming_it(kind, message, call):
    with pytest.raises(kind, match=message) as e:
        call()
    assert type(e.value) is kind  # not the binding's RuntimeError nor a GraphError


def test_a_number_beyond_a_double_is_the_clis_graph_error(cli):
    big = 10**400
    p = run_cli(cli, "validate", PAPER, "--set", f"diff.delta={big}", check=False)
    assert p.returncode == 2
    with pytest.raises(blockflow.GraphError) as e:
        blockflow.validate(PAPER, set={"diff.delta": big})
    assert str(e.value) == p.stderr.strip().replace("--set ", "set ")
    g = json.loads(PAPER.read_text())
    g["blocks"]["diff"]["params"]["delta"] = big
    with pytest.raises(blockflow.GraphError, match="<dict>: .*number overflow"):
        blockflow.validate(g)
    s = dict(STUDY, grid={"diff.delta": [big]})
    with pytest.raises(blockflow.GraphError, match="<dict>: .*number overflow"):
        blockflow.study(s)


def test_paths_as_bytes_and_path_objects(tmp_path):
    import pathlib
    fixtures = {t["name"] for t in blockflow.blocks(plugin_path=os.fsencode(FIXTURES))}
    assert "throws_in_step" in fixtures  # one folder, not its bytes one by one
    assert fixtures == {t["name"] for t in blockflow.blocks(plugin_path=(pathlib.Path(FIXTURES),))}
    assert blockflow.validate(os.fsencode(PAPER)) == blockflow.validate(PAPER)
    r = blockflow.run(os.fsencode(PAPER), set={"simulation.t_end": 1, "metrics.t_from": 0},
                      out=os.fsencode(tmp_path / "b"))
    assert r.out == str(tmp_path / "b") and (tmp_path / "b" / "two_step_fig4-6.csv").exists()


def test_numpy_values_in_set_are_their_numbers():
    import numpy as np
    v = blockflow.validate(PAPER, set={"simulation.t_end": np.int64(3), "diff.delta": np.float32(0.5),
                                       "metrics.t_from": np.float16(0)})
    assert v["steps"] == 3 * 8000  # dt = 1/8000
