"""``hlle-uv compare``: exit codes, tolerances and the table."""

import json
import re

import pytest
from click.testing import CliRunner

from hlle_uv.app.compare import compare_metric, load_entries, parse_tolerance
from hlle_uv.cli import main
from hlle_uv.errors import EXIT_GATE, EXIT_INPUT, EXIT_OK, EXIT_USAGE, InputError, UsageError

METRICS = {"stretch_l2": 1.05, "stretch_linf": 1.8, "conformal": 1.02, "area": 0.03,
           "flipped": 2, "degenerate": 0, "uv_fill": 0.6, "overlap": 0.001,
           "boundary_intersections": 0, "seams": 0, "charts": 1,
           "n_vertices": 1000, "n_faces": 1900, "seconds": {"total": 3.0}}


def _summary(path, meshes):
    files = [{"input": f"meshes/{name}", "output": f"out/{name}.glb", "status": "ok",
              "exit_code": 0, "error": None, "seconds": 1.0,
              "metrics": dict(METRICS, input=f"meshes/{name}", **changes)}
             for name, changes in meshes.items()]
    path.write_text(json.dumps({"files": files, "exit_code": 0}))
    return path


@pytest.fixture()
def runner():
    return CliRunner()


def _compare(runner, *args):
    return runner.invoke(main, ["compare", *map(str, args)])


def test_identical_and_improved_pass(runner, tmp_path):
    base = _summary(tmp_path / "base.json", {"a.obj": {}, "b.ply": {}})
    same = _summary(tmp_path / "same.json", {"a.obj": {}, "b.ply": {}})
    result = _compare(runner, base, same)
    assert result.exit_code == EXIT_OK and "no regression in 2 meshes" in result.stdout
    better = _summary(tmp_path / "better.json",
                      {"b.ply": {"stretch_l2": 1.01, "flipped": 0, "uv_fill": 0.7}, "a.obj": {}})
    result = _compare(runner, base, better)
    assert result.exit_code == EXIT_OK, result.output
    assert result.stdout.count("improved") == 3
    # Timings differ run to run and are not compared.
    slower = _summary(tmp_path / "slower.json", {"a.obj": {"seconds": {"total": 9.0}}, "b.ply": {}})
    assert _compare(runner, base, slower).exit_code == EXIT_OK


def test_five_percent_worse_stretch_regresses_and_is_named(runner, tmp_path):
    base = _summary(tmp_path / "base.json", {"face.obj": {}, "woody.obj": {}, "maze.obj": {}})
    worse = _summary(tmp_path / "cur.json",
                     {"face.obj": {}, "woody.obj": {"stretch_l2": 1.05 * 1.05}, "maze.obj": {}})
    result = _compare(runner, base, worse, "--tolerance", "stretch_l2=0.01")
    assert result.exit_code == EXIT_GATE
    rows = [line for line in result.stdout.splitlines() if "REGRESSED" in line]
    assert len(rows) == 1 and "woody.obj" in rows[0] and "stretch_l2" in rows[0]
    assert "+5.00%" in rows[0]
    assert "woody.obj: stretch_l2" in result.stdout.splitlines()[-1]
    # A 10% tolerance accepts it; so does a large absolute one.
    assert _compare(runner, base, worse, "--tolerance", "stretch_l2=0.1").exit_code == EXIT_OK
    assert _compare(runner, base, worse, "--tolerance", "stretch_l2=0,0.06").exit_code == EXIT_OK
    assert _compare(runner, base, worse, "--rtol", "0.1").exit_code == EXIT_OK
    assert _compare(runner, base, worse, "--ignore", "stretch_l2").exit_code == EXIT_OK


def test_counts_missing_failed_and_new_meshes(runner, tmp_path):
    base = _summary(tmp_path / "base.json", {"a.obj": {}, "b.obj": {}})
    more_flips = _summary(tmp_path / "flips.json", {"a.obj": {"flipped": 3}, "b.obj": {}})
    assert _compare(runner, base, more_flips).exit_code == EXIT_GATE
    assert _compare(runner, base, more_flips, "--tolerance", "flipped=0,1").exit_code == EXIT_OK
    # A mesh that vanished or failed is a regression; a new one is not.
    only_a = _summary(tmp_path / "only_a.json", {"a.obj": {}, "c.obj": {}})
    result = _compare(runner, base, only_a)
    assert result.exit_code == EXIT_GATE and "MISSING" in result.stdout and "new" in result.stdout
    failed = json.loads(base.read_text())
    failed["files"][1].update(status="error", metrics=None, exit_code=1, error="empty file")
    (tmp_path / "failed.json").write_text(json.dumps(failed))
    result = _compare(runner, base, tmp_path / "failed.json")
    assert result.exit_code == EXIT_GATE and "FAILED" in result.stdout
    # A degenerate map (null = inf stretch) regresses.
    inf = _summary(tmp_path / "inf.json", {"a.obj": {"stretch_l2": None}, "b.obj": {}})
    assert _compare(runner, base, inf).exit_code == EXIT_GATE
    # A different mesh (vertex count) regresses whatever the direction.
    fewer = _summary(tmp_path / "fewer.json", {"a.obj": {"n_vertices": 999}, "b.obj": {}})
    assert _compare(runner, base, fewer).exit_code == EXIT_GATE


def test_single_files_and_json_lines(runner, tmp_path):
    one = tmp_path / "one.json"
    one.write_text(json.dumps(dict(METRICS, input="x/scan.ply", name="scan.ply")))
    other = tmp_path / "other.json"
    other.write_text(json.dumps(dict(METRICS, input="scan.glb", stretch_l2=1.2)))
    assert _compare(runner, one, one).exit_code == EXIT_OK
    assert _compare(runner, one, other).exit_code == EXIT_GATE
    # Batch stdout (JSON lines) matches a summary; scan.ply pairs with scan.glb by stem.
    lines = tmp_path / "lines.jsonl"
    lines.write_text("\n".join(json.dumps({"input": "scan.glb", "status": "ok", "metrics": METRICS})
                               for _ in range(1)) + "\n")
    base = _summary(tmp_path / "base.json", {"scan.ply": {}})
    assert _compare(runner, base, lines).exit_code == EXIT_OK


@pytest.mark.parametrize("content", ["", "{not json", '{"hello": 1}', "[]",
                                     '{"files": [{"input": "a", "stretch_l2": 1}, {"input": "a", "stretch_l2": 1}]}'],
                         ids=["empty", "invalid", "no-metrics", "empty-list", "duplicate"])
def test_unreadable_input_exit_1(runner, tmp_path, content):
    good = _summary(tmp_path / "good.json", {"a.obj": {}})
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    for args in ((good, bad), (bad, good)):
        result = _compare(runner, *args)
        assert result.exit_code == EXIT_INPUT
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and str(bad) in lines[0] and "Traceback" not in result.output
    result = _compare(runner, good, tmp_path / "missing.json")
    assert result.exit_code == EXIT_INPUT and "not found" in result.stderr


def test_bad_tolerance_is_usage(runner, tmp_path):
    good = _summary(tmp_path / "good.json", {"a.obj": {}})
    for spec in ("stretch_l2", "stretch_l2=x", "=0.1", "stretch_l2=-1", "a=1,2,3"):
        result = _compare(runner, good, good, "--tolerance", spec)
        assert result.exit_code == EXIT_USAGE, spec
    with pytest.raises(UsageError):
        parse_tolerance("flipped=")
    assert parse_tolerance("flipped=0,2") == ("flipped", 0.0, 2.0)


def test_compare_metric_directions():
    assert compare_metric("m", "uv_fill", 0.5, 0.4, rtol=0.1, atol=0, direction=1).verdict == "regressed"
    assert compare_metric("m", "uv_fill", 0.5, 0.6, rtol=0, atol=0, direction=1).verdict == "improved"
    assert compare_metric("m", "s", None, 1.0, rtol=0, atol=0, direction=-1).verdict == "improved"
    assert compare_metric("m", "s", None, None, rtol=0, atol=0, direction=-1).verdict == "same"
    assert compare_metric("m", "x", 1.0, 0.5, rtol=0, atol=0, direction=None).verdict == "regressed"


def test_load_entries_reads_our_summary_format(tmp_path):
    path = _summary(tmp_path / "s.json", {"a.obj": {}, "b.obj": {}})
    entries, single = load_entries(path)
    assert [e.key for e in entries] == ["a.obj", "b.obj"] and not single


def _record(**metrics):
    return {"input": "a.obj", "status": "ok", "metrics": dict(METRICS, **metrics)}


_HUGE_INT = "1" + "0" * 400
_MALFORMED = {
    "deep-array": b"[" * 100_000,
    "deep-object": b'{"a":' * 100_000,
    # Deep, but within Python's recursion limit: parsed, then refused.
    "deep-value": ('{"input": "a.obj", "stretch_l2": 1, "error": '
                   + "[" * 900 + "]" * 900 + "}").encode(),
    "int-400-digits": ('{"input": "a.obj", "stretch_l2": ' + _HUGE_INT + "}").encode(),
    "int-5000-digits": ('{"input": "a.obj", "n_faces": 1' + "0" * 5000 + "}").encode(),
    "float-overflow": b'{"input": "a.obj", "stretch_l2": 1e400}',
    "nan": b'{"input": "a.obj", "stretch_l2": NaN}',
    "infinity": b'{"files": [{"input": "a.obj", "stretch_l2": -Infinity}]}',
    "string-metric": b'{"input": "a.obj", "stretch_l2": "1.0"}',
    "list-records": b"[[1, 2], [3]]",
    "number-record": b'{"files": [{"input": "a.obj", "flipped": 0}, 7]}',
    "scalar": b"42",
    "not-utf8": b'{"input": "a\xff\xfe.obj", "stretch_l2": 1}',
    "lines-bad-line": ("\n".join(json.dumps(_record()) .replace("a.obj", f"m{i}.obj")
                                 for i in range(4)) + "\n{oops\n").encode(),
    "lines-not-object": (json.dumps(_record()) + "\n[1]\n").encode(),
    "nested-metrics-bad": json.dumps({"files": [_record(flipped=[1])]}).encode(),
}


@pytest.mark.parametrize("content", list(_MALFORMED.values()), ids=list(_MALFORMED))
def test_malformed_input_is_one_line_exit_1(runner, tmp_path, content):
    good = _summary(tmp_path / "good.json", {"a.obj": {}})
    bad = tmp_path / "bad.json"
    bad.write_bytes(content)
    for args in ((good, bad), (bad, good)):
        result = _compare(runner, *args)
        assert isinstance(result.exception, SystemExit), repr(result.exception)
        assert result.exit_code == EXIT_INPUT
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"hlle-uv: error: {bad}: "), lines
        assert "Traceback" not in result.output


def test_json_lines_error_names_the_line(tmp_path):
    path = tmp_path / "lines.jsonl"
    path.write_bytes(_MALFORMED["lines-bad-line"])
    with pytest.raises(InputError, match=r"^line 5: "):
        load_entries(path)
    path.write_bytes(_MALFORMED["lines-not-object"])
    with pytest.raises(InputError, match=r"^line 2: "):
        load_entries(path)


def test_file_size_is_bounded_before_reading(tmp_path, monkeypatch):
    path = _summary(tmp_path / "s.json", {"a.obj": {}})
    monkeypatch.setattr("hlle_uv.app.compare.MAX_FILE_BYTES", path.stat().st_size - 1)
    with pytest.raises(InputError, match="larger than"):
        load_entries(path)
    monkeypatch.setattr("hlle_uv.app.compare.MAX_FILE_BYTES", path.stat().st_size)
    assert [e.key for e in load_entries(path)[0]] == ["a.obj"]


def test_utf8_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(dict(METRICS, input="a.obj")).encode())
    entries, single = load_entries(path)
    assert single and entries[0].key == "a.obj"


def _mutations(text, rng):
    """A few seeded edits of text: byte flips, cuts, insertions, duplications."""
    data = bytearray(text.encode())
    pieces = [b"[", b"{", b"]", b"}", b'"', b",", b":", b"\n", b"NaN", b"-Infinity",
              b"1e999", b"9" * 400, b"null", b"true", b"\xff", b"\x00", b"[[[[", b'"x"']
    for _ in range(rng.integers(1, 4)):
        at = int(rng.integers(0, len(data) + 1))
        kind = rng.integers(0, 5)
        numbers = list(re.finditer(rb"-?[0-9][0-9.e+-]*", bytes(data)))
        if kind == 4 and numbers:
            # A value swapped for another token: where the checks of values bite.
            hit = numbers[int(rng.integers(0, len(numbers)))]
            data[hit.start():hit.end()] = pieces[int(rng.integers(0, len(pieces)))]
        elif kind == 0 and data:
            data[min(at, len(data) - 1)] = int(rng.integers(0, 256))
        elif kind == 1:
            del data[at:at + int(rng.integers(1, 20))]
        elif kind == 2:
            data[at:at] = pieces[int(rng.integers(0, len(pieces)))]
        else:
            end = min(len(data), at + int(rng.integers(1, 40)))
            data[at:at] = data[at:end]
    return bytes(data)


def test_fuzzed_files_load_or_raise_input_error(tmp_path):
    """Seeded mutations of valid files: InputError or entries, never another exception."""
    import numpy as np

    from hlle_uv.app.compare import compare, format_table

    valid = [
        json.dumps(dict(METRICS, input="x/a.obj")),
        json.dumps({"files": [_record(), dict(_record(), input="b.obj")], "exit_code": 0}),
        "\n".join(json.dumps(dict(_record(), input=f"m{i}.obj")) for i in range(3)) + "\n",
    ]
    base = [load_entries(_write(tmp_path / f"v{i}.json", text.encode()))[0]
            for i, text in enumerate(valid)]
    rng = np.random.default_rng(20261223)
    outcomes = {"loaded": 0, "refused": 0}
    for case in range(240):
        which = case % len(valid)
        path = _write(tmp_path / "fuzz.json", _mutations(valid[which], rng))
        try:
            entries, single = load_entries(path)
        except InputError:
            outcomes["refused"] += 1
            continue
        outcomes["loaded"] += 1
        assert entries and all(isinstance(e.key, str) for e in entries)
        # What loads also compares and prints, both ways round.
        for b, c in ((base[which], entries), (entries, base[which])):
            format_table(compare(b, c, single=single), show_all=True)
    assert outcomes["loaded"] > 10 and outcomes["refused"] > 10, outcomes


def _write(path, data):
    path.write_bytes(data)
    return path


def test_custom_metric_that_is_not_a_number_names_file_and_mesh(runner, tmp_path):
    good = _summary(tmp_path / "good.json", {"a.obj": {"custom": 1.0}})
    bad = _summary(tmp_path / "bad.json", {"a.obj": {"custom": "fast"}})
    result = _compare(runner, good, bad, "--tolerance", "custom=0.1")
    assert result.exit_code == EXIT_INPUT and isinstance(result.exception, SystemExit)
    assert result.stderr.strip() == (f"hlle-uv: error: {bad}: a.obj: "
                                     "custom is a string, not a number")
    # Not compared, not looked at.
    assert _compare(runner, good, bad).exit_code == EXIT_OK


@pytest.mark.parametrize("args", [["--rtol", "nan"], ["--rtol", "inf"], ["--atol", "nan"],
                                  ["--tolerance", "flipped=0,inf"], ["--tolerance", "flipped=nan"]])
def test_non_finite_tolerances_are_usage(runner, tmp_path, args):
    good = _summary(tmp_path / "good.json", {"a.obj": {}})
    result = _compare(runner, good, good, *args)
    assert result.exit_code == EXIT_USAGE and isinstance(result.exception, SystemExit)
    assert len(result.stderr.strip().splitlines()) == 1


def test_default_tolerance_is_one_in_a_million(runner, tmp_path):
    base = _summary(tmp_path / "base.json", {"a.obj": {}})
    tiny = _summary(tmp_path / "tiny.json", {"a.obj": {"stretch_l2": 1.05 * (1 + 0.9e-6)}})
    small = _summary(tmp_path / "small.json", {"a.obj": {"stretch_l2": 1.05 * (1 + 2e-6)}})
    assert _compare(runner, base, tiny).exit_code == EXIT_OK
    assert _compare(runner, base, small).exit_code == EXIT_GATE
