"""The independent straight-line reader: lines between consecutive states only, judged against the map."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
from mcap.writer import Writer

from reformation.analysis.straight_lines import judge, polyline, read
from reformation.protocol.map import Grid


def walled() -> Grid:
    blocked = np.zeros((3, 3), dtype=bool)
    blocked[1, 1] = True                   # the middle cell of 3 x 3 one-metre cells
    return Grid(blocked=blocked, resolution=1.0)


def test_a_corner_left_out_of_the_recording_cuts_through_the_obstacle_and_a_knot_there_does_not():
    sparse = polyline(0, [0.0, 4.0], [0.5, 2.5], [0.5, 2.5])             # (0.5, 0.5) .. (2.5, 2.5): a chord
    v = judge([sparse], 0.2, walled())
    (c,) = v.crossings
    assert (c.robot, c.t0, c.t1) == (0, 0.0, 4.0) and c.depth_m == pytest.approx(0.5, abs=0.02)
    knots = polyline(0, [0.0, 2.0, 4.0], [0.5, 2.5, 2.5], [0.5, 0.5, 2.5])   # round the corner (2.5, 0.5)
    assert judge([knots], 0.2, walled()).crossings == []


def test_two_robots_meeting_between_their_states_are_one_contact_episode():
    a = polyline(0, [0.0, 2.0], [0.0, 4.0], [0.0, 0.0])
    b = polyline(1, [0.0, 2.0], [4.0, 0.0], [0.05, 0.05])                # head-on, 5 cm apart sideways
    v = judge([a, b], 0.5, None)
    assert len(v.contacts) == 1
    ra, rb, t_start, closest = v.contacts[0]
    assert (ra, rb) == (0, 1) and 0.5 < t_start < 1.0 and closest == pytest.approx(0.05, abs=0.01)
    assert v.min_separation_m == pytest.approx(0.05, abs=0.01)
    assert v.states == 4 and v.states_per_robot_s == pytest.approx(1.0)


def test_parallel_lanes_two_radii_apart_are_no_contact():
    a = polyline(0, [0.0, 1.0, 3.0], [0.0, 1.0, 3.0], [0.0, 0.0, 0.0])
    b = polyline(1, [0.0, 3.0], [0.0, 3.0], [1.0, 1.0])
    v = judge([a, b], 0.5, None)
    assert v.contacts == [] and v.min_separation_m == pytest.approx(1.0)


def test_it_reads_states_and_the_map_from_an_mcap_stream():
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    schema = w.register_schema("x", "jsonschema", b"{}")
    state = w.register_channel("reform/r1/robot/0/state", "json", schema)
    setup = w.register_channel("reform/r1/coordinator/setup", "json", schema)
    w.add_message(setup, 0, json.dumps({"size": [3.0, 3.0], "resolution": 1.0, "robot_radius": 0.2,
                                        "obstacles": [[1.2, 1.2, 1.8, 1.8]]}).encode(), 0)
    for k, (t, x, y) in enumerate([(0.0, 0.5, 0.5), (4.0, 2.5, 2.5)]):
        w.add_message(state, k + 1, json.dumps({"robot": 0, "t": t, "x": x, "y": y, "next": [[2.5, 0.5]]}).encode(),
                      k + 1)
    w.finish()
    buf.seek(0)
    v = read(buf)
    assert v.robots == 1 and v.states == 2 and len(v.crossings) == 1    # ``next`` is not used
    assert "1 segments through obstacles" in v.line()
