"""The Foxglove layout ``reform export --format foxglove`` writes beside its .mcap: built for the run's map with
the SDK's layout classes, written in the classic import-layout JSON both Foxglove and Lichtblick read."""

from __future__ import annotations

import json
import math

import foxglove.layouts as fl
import pytest

from reformation.analysis import foxglove as fx
from reformation.analysis.foxglove_layout import classic, layout_for, sdk_layout
from tests.reformation.foxglove_ws import layout_topics


def panels(node) -> list[str]:
    return [node] if isinstance(node, str) else panels(node["first"]) + panels(node["second"])


def test_the_layout_is_generated_for_the_map():
    a, b = layout_for((400.0, 100.0)), layout_for((30.0, 20.0))
    for layout, (w, h) in ((a, (400.0, 100.0)), (b, (30.0, 20.0))):
        assert set(layout) >= {"configById", "globalVariables", "layout"}
        assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
        cam = layout["configById"]["3D!reform-map"]["cameraState"]
        assert cam["targetOffset"] == [w / 2, h / 2, 0.0]                  # centred on the map
        assert cam["perspective"] is False and cam["phi"] == 0.0            # seen from straight above
        # the whole map fits the (1.6 : 1) view: visible height = 2 d tan(fovy / 2)
        seen = 2 * cam["distance"] * math.tan(math.radians(cam["fovy"]) / 2)
        assert seen >= h and seen * 1.6 >= w
    assert a["configById"]["3D!reform-map"]["cameraState"]["distance"] > \
        b["configById"]["3D!reform-map"]["cameraState"]["distance"]


def test_frame_settings_are_where_the_apps_read_them_and_titles_are_for_both():
    layout = layout_for((30.0, 20.0))
    three_d = layout["configById"]["3D!reform-map"]
    assert three_d["followTf"] == fx.FRAME
    frames = three_d["scene"]["transforms"]                 # scene-wide frame settings (Foxglove and Lichtblick)
    assert frames["showLabel"] is False and 0 < frames["axisSize"] <= 0.5
    for per_frame in three_d.get("transforms", {}).values():   # the top-level map is frame id -> settings
        assert set(per_frame) <= {"visible", "xyzOffset", "rpyCoefficient"}
    for pid, config in layout["configById"].items():
        assert config["foxglovePanelTitle"] == config["lichtblickPanelTitle"] != "", pid
    assert {pid.split("!")[0] for pid in layout["configById"]} == {"3D", "Table", "RosOut", "Plot", "RawMessages"}


def test_the_settings_are_the_sdks():
    """Each classic config is exactly the SDK's serialisation of that panel's typed config, plus the titles."""
    sdk = json.loads(sdk_layout((30.0, 20.0)).to_json())

    def sdk_panels(node):
        if node["type"] == "panel":
            return [node]
        return [p for item in node["items"] for p in sdk_panels(item["content"])]

    by_type = {p["panelType"]: p for p in sdk_panels(sdk["content"])}
    layout = classic(sdk_layout((30.0, 20.0)))
    for pid, config in layout["configById"].items():
        kind = {"3D": "ThreeDee", "RosOut": "Log"}.get(pid.split("!")[0], pid.split("!")[0])
        stripped = {k: v for k, v in config.items() if k not in ("foxglovePanelTitle", "lichtblickPanelTitle")}
        assert stripped == by_type[kind]["config"], pid
    with pytest.raises(ValueError, match="only panels and splits"):
        classic(fl.Layout(content=fl.TabContainer(tabs=[fl.TabItem(title="x", content=fl.PlotPanel())])))


def test_every_topic_the_layout_names_is_one_the_translator_serves():
    """The same channels live (the bridge) and in an export: the layout names only those."""
    assert layout_topics(layout_for((30.0, 30.0))) <= set(fx.TOPICS)
