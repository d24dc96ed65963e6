"""Fuzz the `.plan`, `.waypoints` and `.parm` readers with damaged real documents.

A damaged file is either read (and what was read renders and reads back without error) or
refused with `PlanError` / `ParmFileError`; no other exception ever escapes. Inputs: QGC's
documented plan example, MAVLink's documented WPL 110 example and the fcu's own full parameter
list, damaged as JSON trees, as text tokens and as raw bytes.
"""

from __future__ import annotations

import copy
import json
import math
from collections import Counter

import numpy as np
import pytest

from fcu.core import ParameterStore
from gcs.mission_plan import PlanError
from gcs.parm_file import ParmFileError, parse_parm, read_parm, render_parm
from gcs.plan_file import parse_plan, read_plan, render_plan
from gcs.waypoints_file import parse_waypoints, read_waypoints, render_waypoints
from tests.fuzz.mutators import damage, mutate_text, scaled
from tests.unit.gcs.test_plan_files import QGC_PLAN, WPL_TEXT

DOCS = 2000  # per format, x QUADSITL_FUZZ_SCALE

_JSON_EDGES = (None, True, "", "x", [], {}, [None], math.nan, math.inf, -math.inf, 1e308, -1,
               0, 2**64, -(2**63), 10**400, 1.5, "Plan", [1, 2],
               {"type": "SimpleItem"})  # fmt: skip


def _nodes(obj, path=()):
    yield path
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _nodes(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _nodes(v, (*path, i))


def mutate_json(doc, rng: np.random.Generator):
    """The document with 1-3 nodes replaced by edge values, deleted or duplicated."""
    doc = copy.deepcopy(doc)
    for _ in range(int(rng.integers(1, 4))):
        paths = [p for p in _nodes(doc) if p]
        if not paths:
            return _JSON_EDGES[int(rng.integers(len(_JSON_EDGES)))]
        path = paths[int(rng.integers(len(paths)))]
        parent = doc
        for key in path[:-1]:
            parent = parent[key]
        key = path[-1]
        r = rng.random()
        if r < 0.7:
            parent[key] = copy.deepcopy(_JSON_EDGES[int(rng.integers(len(_JSON_EDGES)))])
        elif r < 0.85:
            del parent[key]
        elif isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        else:
            parent[key] = [copy.deepcopy(parent[key])] * 3
    return doc


def _check(kind: str, text_or_bytes, read, parse, render, error, tmp_path, tally) -> None:
    path = tmp_path / "doc"
    try:
        if isinstance(text_or_bytes, bytes):
            path.write_bytes(text_or_bytes)
            got = read(path)
        else:
            got = parse(text_or_bytes)
    except error:
        tally[f"{kind}:refused"] += 1
        return
    except Exception as exc:  # the invariant under test
        pytest.fail(f"{kind}: {type(exc).__name__}: {exc}\ninput: {text_or_bytes!r:.300}")
    tally[f"{kind}:read"] += 1
    try:
        parse(render(got))
    except Exception as exc:
        pytest.fail(f"{kind}: read but does not read back: {type(exc).__name__}: {exc}\n"
                    f"input: {text_or_bytes!r:.300}")  # fmt: skip


def test_plan_reader_refuses_damaged_plans_with_plan_error(tmp_path):
    rng = np.random.default_rng(21)
    text = json.dumps(QGC_PLAN)
    tally: Counter[str] = Counter()
    n = scaled(DOCS)
    for i in range(n):
        r = i % 3
        if r == 0:
            data = json.dumps(mutate_json(QGC_PLAN, rng))
        elif r == 1:
            data = mutate_text(text, rng)
        else:
            data = damage(text.encode(), rng)[1]
        _check("plan", data, read_plan, parse_plan, render_plan, PlanError, tmp_path, tally)
    print(f"\n.plan fuzz: {n} documents {dict(tally)}")
    assert tally["plan:refused"] > n // 4 and tally["plan:read"] > 0


def test_waypoints_reader_refuses_damaged_files_with_plan_error(tmp_path):
    rng = np.random.default_rng(22)
    tally: Counter[str] = Counter()
    n = scaled(DOCS)
    for i in range(n):
        data = mutate_text(WPL_TEXT, rng) if i % 2 else damage(WPL_TEXT.encode(), rng)[1]
        _check("waypoints", data, read_waypoints, parse_waypoints, render_waypoints, PlanError,
               tmp_path, tally)  # fmt: skip
    print(f"\n.waypoints fuzz: {n} documents {dict(tally)}")
    assert tally["waypoints:refused"] > n // 4 and tally["waypoints:read"] > 0


def test_parm_reader_refuses_damaged_files_with_parm_file_error(tmp_path):
    rng = np.random.default_rng(23)
    text = render_parm(dict(ParameterStore().items()), header="fuzz seed")
    tally: Counter[str] = Counter()
    n = scaled(DOCS)

    def render(entries):
        return render_parm(dict(entries))

    for i in range(n):
        data = mutate_text(text, rng) if i % 2 else damage(text.encode(), rng)[1]
        _check("parm", data, read_parm, parse_parm, render, ParmFileError, tmp_path, tally)
    print(f"\n.parm fuzz: {n} documents {dict(tally)}")
    assert tally["parm:refused"] > n // 10 and tally["parm:read"] > 0
