"""Property test of ``flatlab simulate`` over the scenario schema (hypothesis).

Every generated scenario must end in one of two ways, never anything else:

* exit 0, one strict JSON document on stdout (no NaN / Infinity), every number in it finite,
  ``"diverged": false``, and nothing on stderr but ``flatlab: warning:`` lines;
* exit 2, nothing on stdout (or, for a run that diverged, a strict JSON document flagged
  ``"diverged": true``) and exactly one stderr line ``flatlab: error: FILE: KEY: message``
  naming a key.

The scenarios mix sensible values with hostile ones (zero, negative, huge, tiny, ``inf``,
``nan``, wrong types, unknown keys). Durations are short and robots few, and the command runs
in-process, so the suite takes well under a minute; ``derandomize`` makes it the same every run.
"""

from __future__ import annotations

import io
import json
import math
import re
import tempfile
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from flatlab.cli import main

HOSTILE = [
    0,
    -1,
    0.0,
    -2.5,
    1e300,
    -1e300,
    5e-324,
    1e-9,
    1e7,
    math.inf,
    -math.inf,
    math.nan,
    True,
    "1.0",
    [1.0],
    {"a": 1.0},
]


def num(lo: float, hi: float):
    """A float in [lo, hi], often at an end of the range."""
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False) | st.sampled_from([lo, hi])


def pair(lo, hi):
    return st.lists(num(lo, hi), min_size=2, max_size=2)


def gains(hi=30.0):
    return st.fixed_dictionaries({"x": pair(0.1, hi), "y": pair(0.1, hi)})


def pose():
    return st.lists(num(-3.0, 3.0), min_size=3, max_size=3)


def optional(d: dict) -> st.SearchStrategy:
    """A table with each key present or not."""
    return st.fixed_dictionaries({}, optional=d)


def follower(i: int):
    return st.fixed_dictionaries(
        {
            "name": st.just(f"f{i}"),
            "distance": num(0.1, 2.0),
            "bearing": num(-3.0, 3.0),
            "gains": gains(),
        },
        optional={
            "initial": pose(),
            "leader": st.sampled_from(["leader"] + [f"f{j}" for j in range(i)]),
        },
    )


@st.composite
def clean_scenarios(draw):
    """Valid by the schema (the values may still be too stiff, too long, ...)."""
    doc = {"duration": draw(num(0.2, 3.0))}
    doc |= draw(
        optional(
            {
                "dt": st.sampled_from([0.01, 0.02, 0.05]) | num(1e-3, 0.3),
                "settle": num(0.0, 1.0),
                "name": st.just("fuzz"),
            }
        )
    )
    doc["leader"] = draw(
        st.fixed_dictionaries(
            {
                "start": pair(-2.0, 2.0),
                "goal": pair(-2.0, 2.0),
                "gains": gains(20.0) | gains(400.0),
            },
            optional={"initial": pose(), "start_heading": num(-3.0, 3.0)},
        )
    )
    # Zero-length and tiny leader moves are the planner's degenerate cases, tested with the
    # planner itself (tests/test_trajectory.py); here every leader moves at least 5 cm.
    start, goal = doc["leader"]["start"], doc["leader"]["goal"]
    assume(math.hypot(goal[0] - start[0], goal[1] - start[1]) >= 0.05)
    n = draw(st.integers(0, 2))
    if n:
        doc["followers"] = [draw(follower(i)) for i in range(n)]
    doc |= draw(
        optional(
            {
                "formation": optional(
                    {
                        "bearing_frame": st.sampled_from(["leader", "follower"]),
                        "reference": st.sampled_from(["planned", "measured"]),
                    }
                ),
                "controller": optional(
                    {
                        "v_floor": num(1e-3, 0.5),
                        "omega_max": num(0.5, 10.0),
                        "saturate_wheels": st.booleans(),
                    }
                ),
                "robot": optional(
                    {"r": num(0.02, 0.2), "b": num(0.05, 0.5), "wheel_speed_max": num(5.0, 50.0)}
                ),
            }
        )
    )
    if draw(st.booleans()):
        doc["plant"] = {"model": "dynamic"} | draw(
            optional(
                {
                    "actuation": st.sampled_from(["computed_torque", "wheel_pi"]),
                    "delay": st.sampled_from([0.0, 0.01, 0.02, 0.05]) | num(0.0, 0.3),
                    "omega_bandwidth": num(1.0, 60.0),
                    "wheel_pi": pair(0.0, 2.0),
                }
            )
        )
        doc |= draw(
            optional(
                {
                    "noise": st.fixed_dictionaries(
                        {"pose": st.lists(num(0.0, 0.01), min_size=3, max_size=3)}
                    ),
                    "uncertainty": optional({"m": num(0.0, 0.3), "r": num(0.0, 0.05)}),
                    "monte_carlo": optional(
                        {
                            "trials": st.integers(1, 3),
                            "seed": st.integers(0, 5),
                            "chunk_size": st.integers(1, 4),
                        }
                    ),
                }
            )
        )
    return doc


def _leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(value, list) and value and all(isinstance(x, dict) for x in value):
        for i, v in enumerate(value):
            yield from _leaves(v, (*path, i))
    else:
        yield path


@st.composite
def scenarios(draw):
    """A clean scenario, or one with a single fault: a hostile value, an unknown or missing key."""
    doc = draw(clean_scenarios())
    fault = draw(st.sampled_from(["none", "none", "value", "unknown key", "missing key"]))
    leaves = list(_leaves(doc))
    path = draw(st.sampled_from(leaves))
    *parents, last = path
    table = doc
    for k in parents:
        table = table[k]
    if fault == "value":
        table[last] = draw(st.sampled_from(HOSTILE))
    elif fault == "unknown key":
        table["surprise"] = 1.0
    elif fault == "missing key":
        del table[last]
    return doc


# --------------------------------------------------------------------------- a small TOML writer


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def to_toml(doc: dict) -> str:
    lines, tables = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((f"[{k}]", v))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables.extend((f"[[{k}]]", x) for x in v)
        else:
            lines.append(f"{k} = {_value(v)}")
    for header, table in tables:
        lines.append(header)
        lines.extend(f"{k} = {_value(x)}" for k, x in table.items())
    return "\n".join(lines) + "\n"


def test_the_writer_round_trips():
    import tomllib

    doc = {
        "duration": 1.0,
        "leader": {"start": [0.0, 1e300], "gains": {"x": [1.0, 2.0]}},
        "followers": [{"name": "a", "x": math.inf}, {"name": "b"}],
    }
    back = tomllib.loads(to_toml(doc))
    assert back == doc


# --------------------------------------------------------------------------- the property

KEYED = re.compile(r"^flatlab: error: (?P<src>[^:]+): (?P<key>[A-Za-z_][\w.\[\], ]*): \S")


def _all_numbers(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _all_numbers(v)
    elif isinstance(value, list):
        for v in value:
            yield from _all_numbers(v)
    elif isinstance(value, int | float) and not isinstance(value, bool):
        yield value


def _strict(text):
    def refuse(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


@settings(
    max_examples=80,
    deadline=None,
    derandomize=True,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_simulate_ends_cleanly_on_any_scenario(doc):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "fuzz.toml"
        path.write_text(to_toml(doc))
        out, err = io.StringIO(), io.StringIO()
        with redirect_stdout(out), redirect_stderr(err), np.errstate(all="warn"):
            rc = main(["simulate", str(path), "--json"])
        out, err = out.getvalue(), err.getvalue()
        event(f"exit {rc}")
        if rc == 2:
            event(err.split(": ")[3] if err.count(": ") > 3 else err)
        assert "Traceback" not in err, err
        lines = [ln for ln in err.splitlines() if ln.strip()]
        if rc == 0:
            result = _strict(out)
            assert result["diverged"] is False
            assert all(math.isfinite(x) for x in _all_numbers(result["robots"]))
            assert all(ln.startswith("flatlab: warning:") for ln in lines), err
        else:
            assert rc == 2, (rc, out, err)
            errors = [ln for ln in lines if not ln.startswith("flatlab: warning:")]
            assert len(errors) == 1, err
            m = KEYED.match(errors[0])
            assert m and m["src"] == str(path), errors[0]
            if out:
                assert _strict(out)["diverged"] is True
        assert [p.name for p in Path(tmp).iterdir()] == ["fuzz.toml"]
