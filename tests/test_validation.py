"""The one validation module: each check's message names the field and the value."""

import math

import numpy as np
import pytest

from swarm_env.validation import (
    check_bool,
    check_choice,
    check_int,
    check_number,
    check_per_motion,
    check_string,
    check_table,
    check_tables,
    check_vector,
    errors_from,
    parse_int,
    parse_int_range,
    parse_number,
)


def test_integers():
    assert check_int("horizon", 8, 1) == 8
    assert check_int("seed", np.int64(3)) == 3 and type(check_int("seed", np.int64(3))) is int
    with pytest.raises(ValueError, match=r"^horizon: expected an integer, got float 2\.5$"):
        check_int("horizon", 2.5, 1)
    with pytest.raises(ValueError, match=r"^horizon: expected an integer, got bool True$"):
        check_int("horizon", True, 1)
    with pytest.raises(ValueError, match=r"^max_steps: must be > 0, got 0$"):
        check_int("max_steps", 0, 1)
    with pytest.raises(ValueError, match=r"^faces: must be >= 3, got 2$"):
        check_int("faces", 2, 3)


def test_numbers():
    assert check_number("dt", 1) == 1.0 and check_number("x", -2.0, nonnegative=False) == -2.0
    with pytest.raises(ValueError, match=r"^dt: expected a number, got str '0\.1'$"):
        check_number("dt", "0.1")
    with pytest.raises(ValueError, match=r"^dt: expected a finite number, got inf$"):
        check_number("dt", math.inf)
    with pytest.raises(ValueError, match=r"^dt: must be > 0, got 0\.0$"):
        check_number("dt", 0.0, positive=True)
    with pytest.raises(ValueError, match=r"^magnitude: must be >= 0, got -0\.1$"):
        check_number("magnitude", -0.1)
    with pytest.raises(ValueError, match="expected a number, got bool False"):
        check_number("gain", False)


def test_bools_strings_and_choices():
    assert check_bool("prune", True) is True
    with pytest.raises(ValueError, match=r"^prune: expected true or false, got 1$"):
        check_bool("prune", 1)
    with pytest.raises(ValueError, match=r"^name: expected a string, got int 3$"):
        check_string("name", 3)
    assert check_choice("solver", "osqp", ("clarabel", "osqp")) == "osqp"
    with pytest.raises(ValueError, match=r"^solver: expected one of \('clarabel', 'osqp'\), got 'ecos'$"):
        check_choice("solver", "ecos", ("clarabel", "osqp"))
    with pytest.raises(ValueError, match=r"^disturbance.kind: unknown kind 'wind'; expected one of \('none',\)$"):
        check_choice("disturbance.kind", "wind", ("none",), noun="kind")


def test_tables_name_the_key_under_its_path():
    assert check_table("robot", {"radius": 1}, ("radius", "v_max")) == {"radius": 1}
    with pytest.raises(ValueError, match=r"^robot.mass: unknown key; allowed keys are \['radius'\]$"):
        check_table("robot", {"mass": 1}, ("radius",))
    with pytest.raises(ValueError, match=r"^colour: unknown key"):
        check_table("", {"colour": "red"}, ("name",))
    with pytest.raises(ValueError, match=r"^robots\[0\].goal: missing field$"):
        check_table("robots[0]", {"start": [0, 0, 0]}, ("start", "goal"), ("start", "goal"))
    with pytest.raises(ValueError, match=r"^robot: expected a table, got list \[1\]$"):
        check_table("robot", [1], ("radius",))
    with pytest.raises(ValueError, match=r"^obstacles: expected an array of tables \(\[\[obstacles\]\]\)"):
        check_tables("obstacles", {"center": [0, 0]})


def test_vectors_name_the_bad_component():
    assert check_vector("goal", [1, -2], 2) == [1.0, -2.0]
    with pytest.raises(ValueError, match=r"^robots\[1\].start: expected a list of 3 numbers, got \[1\.0, 2\.0\]$"):
        check_vector("robots[1].start", [1.0, 2.0], 3)
    with pytest.raises(ValueError, match=r"^goal\[1\]: expected a finite number, got nan$"):
        check_vector("goal", [0.0, math.nan], 2)


def test_per_motion_values():
    assert check_per_motion("variance", None) is None
    assert check_per_motion("variance", [0, 1e-6]) == (0.0, 1e-6)
    assert check_per_motion("disturbance_bound", 0.0068) == 0.0068
    with pytest.raises(ValueError, match="non-empty list"):
        check_per_motion("variance", [])
    with pytest.raises(ValueError, match=r"^disturbance_bound: must be >= 0, got -0\.1$"):
        check_per_motion("disturbance_bound", [0.0, -0.1])


def test_text_values_are_not_truncated():
    assert parse_int("N", "3", 1) == 3 and parse_number("arena", "4.5") == 4.5
    for text in ("3.7", "1.9", "2.5", "3.0", "", "three"):
        with pytest.raises(ValueError, match=rf"^N: expected an integer, got '{text}'$"):
            parse_int("N", text, 1)
    with pytest.raises(ValueError, match=r"^N: must be > 0, got 0$"):
        parse_int("N", "0", 1)
    with pytest.raises(ValueError, match=r"^arena: expected a finite number, got nan$"):
        parse_number("arena", "nan")
    with pytest.raises(ValueError, match=r"^arena: expected a number, got 'big'$"):
        parse_number("arena", "big")


def test_inclusive_ranges():
    assert parse_int_range("seed", "0..99") == range(0, 100) and len(parse_int_range("seed", "0..99")) == 100
    assert parse_int_range("seed", "7..7") == range(7, 8)
    assert parse_int_range("seed", "4") == range(4, 5)
    bad = {
        "5..2": r"empty range, the start 5 is above the end 2",
        "1..": "with both ends",
        "..3": "with both ends",
        "a..3": "expected an integer, got 'a'",
        "0..5..7": "expected an integer, got '5..7'",
        "0..2.5": "expected an integer, got '2.5'",
        "-1..3": "must be >= 0, got -1",
    }
    for text, problem in bad.items():
        with pytest.raises(ValueError, match=rf"^seed: .*{problem}"):
            parse_int_range("seed", text)


def test_errors_from_prefixes_the_owner_once():
    with pytest.raises(ValueError, match=r"^bad.toml: dt: must be > 0, got 0$"):
        with errors_from("bad.toml"):
            check_number("dt", 0, positive=True)
    with pytest.raises(KeyError):  # only ValueErrors are user errors
        with errors_from("bad.toml"):
            raise KeyError("x")
