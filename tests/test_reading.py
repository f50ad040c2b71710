"""Reading a scenario file (reading.py): plain YAML only (no tags, no aliases, no
duplicate keys, YAML 1.2 numbers), and every way a file can be unreadable as one error."""

from __future__ import annotations

import random
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from factories import put, small_dict, write_text
from references import fails

import pursuit_nlp as pn
from pursuit_nlp.reading import MAX_FILE_BYTES

TAG_MISFIT = (
    "YAML error: a value cannot be converted (a number of more than 4300 digits, "
    "or a value that does not fit its tag such as !!int, !!float, !!bool or !!timestamp)"
)


def test_non_finite_numbers_from_yaml(tmp_path: Path) -> None:
    for text, message in [
        (".nan", "pursuers.sensing.lambda: must be finite, not nan"),
        (".inf", "pursuers.sensing.lambda: must be finite, not inf"),
        ("-.Inf", "pursuers.sensing.lambda: must be finite, not -inf"),
        (".NaN", "pursuers.sensing.lambda: must be finite, not nan"),
    ]:
        d = small_dict()
        d["pursuers"]["sensing"]["lambda"] = "@@"
        path = write_text(tmp_path, yaml.safe_dump(d).replace("'@@'", text))
        fails(path, message)


@pytest.mark.parametrize(
    ("text", "value"),
    [("25e-2", 0.25), ("2.5e-1", 0.25), ("1e0", 1.0), ("+.5", 0.5), ("1_0", 10.0), ("1.", 1.0)],
)
def test_numbers_are_read_as_yaml_1_2_writes_them(tmp_path: Path, text: str, value: float) -> None:
    """An exponent without a '.' (``25e-2``) is a number, as in YAML 1.2 (PyYAML's YAML 1.1
    would read it as text); quoted, it is a string, and the message says so."""
    d = small_dict()
    d["pursuers"]["sensing"]["lambda"] = "@@"
    path = write_text(tmp_path, yaml.safe_dump(d).replace("'@@'", text))
    assert pn.load_scenario(path).lambdas.tolist() == [value, value]
    path = write_text(tmp_path, yaml.safe_dump(d).replace("'@@'", f"'{text}'"))
    fails(
        path,
        f"pursuers.sensing.lambda: must be a number, not the string '{text}' (remove the quotes)",
    )


def test_integer_too_long_in_yaml(tmp_path: Path) -> None:
    fails(write_text(tmp_path, "steps: " + "9" * 5000 + "\n"), TAG_MISFIT)


def test_file_with_utf8_bom_and_comments(tmp_path: Path) -> None:
    text = "# a comment\n" + yaml.safe_dump(small_dict(description="Überdeckung λ"))
    sc = pn.load_scenario(write_text(tmp_path, b"\xef\xbb\xbf" + text.encode("utf-8")))
    assert sc.description == "Überdeckung λ"


def test_missing_file(tmp_path: Path) -> None:
    err = fails(tmp_path / "nope.yaml", "no such file")
    assert err.path == ""


def test_directory_instead_of_file(tmp_path: Path) -> None:
    fails(tmp_path, "is a directory, not a scenario file")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            "name: x\nsteps: 3\nregion: {lower: [1, 2\ngrid: 4\n",
            "YAML syntax error: line 4, column 5: expected ',' or ']', but got ':'",
        ),
        (
            "name: x\n steps: 3\n",
            "YAML syntax error: line 2, column 7: mapping values are not allowed here",
        ),
        (
            "name: x\nsteps:\n\t- 1\n",
            "YAML syntax error: line 3, column 1: found character '\\t' that cannot start any token",
        ),
        ("name: *nope\n", "YAML syntax error: line 1, column 7: aliases (*name) are not allowed"),
        (
            "name: &a x\ndescription: *a\n",
            "YAML syntax error: line 2, column 14: aliases (*name) are not allowed",
        ),
        ("steps: 3\nsteps: 4\n", "YAML error: line 2: the key 'steps' is given twice"),
        (
            "name: x\nsteps: \x01\n",
            "YAML syntax error: line 2: unacceptable character #x0001: special characters are not allowed",
        ),
        ("? [1, 2]\n: x\n", "YAML error: line 1: found unhashable key"),
        ("steps: !!int six\n", TAG_MISFIT),
        ("steps: !!float six\n", TAG_MISFIT),
        ("steps: !!bool maybe\n", TAG_MISFIT),
        ("seed: !!timestamp soon\n", TAG_MISFIT),
        ("<<: 5\n", "line 1: YAML tag !!merge not allowed (only plain YAML is read)"),
        ("steps: !six 6\n", "line 1: YAML tag !six not allowed (only plain YAML is read)"),
        (
            "steps: !<tag:example.com,2024:six> 6\n",
            "line 1: YAML tag tag:example.com,2024:six not allowed (only plain YAML is read)",
        ),
    ],
)
def test_yaml_errors(tmp_path: Path, text: str, message: str) -> None:
    fails(write_text(tmp_path, text), message)


def test_deeply_nested_yaml(tmp_path: Path) -> None:
    fails(
        write_text(tmp_path, "steps: " + "[" * 3000 + "]" * 3000 + "\n"),
        "YAML error: the document is nested too deeply",
    )


@pytest.mark.parametrize(
    "text",
    [
        '!!python/object/apply:os.system ["touch {marker}"]\n',
        'name: !!python/object/apply:os.system ["touch {marker}"]\n',
        'name: !!python/object/apply:subprocess.check_call [["touch", "{marker}"]]\n',
        "name: !!python/name:os.system\n",
        'name: !!python/object/new:os.system ["touch {marker}"]\n',
    ],
)
def test_python_tags_are_rejected_and_never_run(tmp_path: Path, text: str) -> None:
    marker = tmp_path / "executed"
    path = write_text(tmp_path, text.format(marker=marker))
    with pytest.raises(
        pn.ScenarioError, match=r"^line 1: YAML tag !!python/[a-z/]+:[a-z_.]+ not allowed"
    ) as info:
        pn.load_scenario(path)
    assert "\n" not in str(info.value)
    assert not marker.exists()


def test_python_tag_message_in_full(tmp_path: Path) -> None:
    path = write_text(tmp_path, 'name: ok\nsteps: !!python/object/apply:os.system ["echo hi"]\n')
    fails(
        path,
        "line 2: YAML tag !!python/object/apply:os.system not allowed (only plain YAML is read)",
    )


def test_binary_garbage(tmp_path: Path) -> None:
    fails(write_text(tmp_path, bytes(range(256)) * 4), "is not a text file (it contains NUL bytes)")
    fails(
        write_text(tmp_path, b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"),
        "is not a text file (it contains NUL bytes)",
    )
    fails(write_text(tmp_path, b"name: \xff\xfe\xfa\n"), "is not a UTF-8 text file")
    rng = random.Random(0)
    for _ in range(20):
        path = write_text(tmp_path, rng.randbytes(512))
        with pytest.raises(pn.ScenarioError) as info:
            pn.load_scenario(path)
        assert "\n" not in str(info.value)


def test_a_file_too_large_is_refused_before_parsing(tmp_path: Path) -> None:
    path = write_text(tmp_path, b"# " + b"x" * MAX_FILE_BYTES + b"\n")
    fails(
        path,
        f"is {MAX_FILE_BYTES + 3:,} bytes; a scenario file may have at most {MAX_FILE_BYTES:,}",
    )


def _cli(*args: str | Path, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """``python -m pursuit_nlp ARGS`` in a subprocess (stdout and stderr captured)."""
    return subprocess.run(
        [sys.executable, "-m", "pursuit_nlp", *map(str, args)],
        check=False,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _one_line(done: subprocess.CompletedProcess[str], needle: str) -> None:
    lines = done.stderr.splitlines()
    assert done.returncode == 2, done.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], lines
    assert done.stdout == ""


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_validate_of_a_device_is_one_line_and_reads_nothing() -> None:
    """/dev/zero never ends: it is refused as not a regular file before any read."""
    fails("/dev/zero", "is not a regular file")
    _one_line(_cli("validate", "/dev/zero", timeout=30), "/dev/zero: is not a regular file")


#: Anchors that would expand without end (recursive) or to 9**10 strings (the alias bomb),
#: as the lines of ``planner.options`` in an otherwise valid scenario file.
_ALIASES = {
    "recursive": "    ipopt.tol: &r [*r]\n",
    "recursive-mapping": "    ipopt.tol: &r {x: *r}\n",
    "bomb": "    a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n"
    + "".join(f"    a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 10)),
}


@pytest.mark.parametrize("kind", sorted(_ALIASES))
def test_anchors_inside_planner_options_are_refused_at_once(tmp_path: Path, kind: str) -> None:
    """Aliases are refused while the file is parsed, wherever they are: the CLI's
    ``validate`` and ``solve`` end with one line naming aliases, quickly, writing nothing."""
    text = yaml.safe_dump(small_dict(planner={"options": {"ipopt.tol": "@@"}}))
    assert text.count("    ipopt.tol: '@@'\n") == 1
    path = write_text(tmp_path, text.replace("    ipopt.tol: '@@'\n", _ALIASES[kind]))
    for argv in (["validate", path], ["solve", path, "-o", tmp_path / "out", "--no-plots"]):
        start = time.monotonic()
        done = _cli(*argv, timeout=5)
        assert time.monotonic() - start < 5
        _one_line(done, "aliases (*name) are not allowed")
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


@pytest.mark.parametrize(
    ("text", "field", "value"),
    [
        ("1.0e3", "pursuers.sensing.lambda", 1000.0),
        ("1e-3", "pursuers.collision_radius", 0.001),
        ("-2.5E+2", "targets.list[0].x0[0]", -250.0),
        ("-2.5E+2", "region.lower[0]", -250.0),
    ],
)
def test_unquoted_exponents_are_numbers(
    tmp_path: Path, text: str, field: str, value: float
) -> None:
    """``1.0e3``, ``1e-3`` and ``-2.5E+2`` unquoted (a capital E, a sign, no '.') are the
    numbers they write, in float fields other than ``steps``."""
    d = put(small_dict(), field, "@@")
    sc = pn.load_scenario(write_text(tmp_path, yaml.safe_dump(d).replace("'@@'", text)))
    read = {
        "pursuers.sensing.lambda": lambda: sc.lambdas.tolist(),
        "pursuers.collision_radius": lambda: [sc.collision_radius],
        "targets.list[0].x0[0]": lambda: [sc.targets[0].x0[0]],
        "region.lower[0]": lambda: [sc.region.lower[0]],
    }[field]()
    assert all(isinstance(x, float) and x == value for x in read), read
