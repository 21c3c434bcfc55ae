# blockflow.validate, blocks, dot, and errors as exceptions with their attributes (the CLI's
# lines and exit statuses, as Python exceptions).
import json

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
    assert str(e.value) == p.stderr.strip()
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
