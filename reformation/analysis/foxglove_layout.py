"""A Foxglove layout for one run's map, built with the SDK's typed layout classes (``foxglove.layouts``).

Pure: no files. :func:`sdk_layout` builds the layout as the SDK's ``Layout`` (panel settings named and
shaped by the SDK); :func:`classic` writes it in the import-layout JSON that both Foxglove
(*Layout* -> *Import from file*) and Lichtblick read: ``configById`` (one entry per panel, keyed
``<PanelType>!<id>``), ``layout`` (the react-mosaic tree of panel ids), ``globalVariables``,
``userNodes``, ``playbackConfig``. :func:`layout_for` is the two in one.

What the settings do:

- the 3D panel follows frame ``map`` and never moves by itself; the camera looks straight down
  (``perspective`` off) at the map's centre (``targetOffset`` = half the map's size, in metres)
  from a distance that shows the whole map;
- frame axes: the scene-wide transform settings (``scene.transforms``: ``showLabel`` off, a small
  ``axisSize``), which is where both apps read them; ``transforms`` at the top of the config is a
  per-frame map (frame id -> visibility and offsets), so settings put there apply to no frame;
- every panel's title is set for both apps: ``foxglovePanelTitle`` (Foxglove) and
  ``lichtblickPanelTitle`` (Lichtblick).
"""

from __future__ import annotations

import json
import math

import foxglove.layouts as fl

from reformation.analysis import foxglove as fx

# The SDK's panel types -> the type names of the classic layout's panel ids ("3D!reform-map").
CLASSIC_TYPE = {"ThreeDee": "3D", "Table": "Table", "Log": "RosOut", "Plot": "Plot", "RawMessages": "RawMessages"}
TITLE_KEYS = ("foxglovePanelTitle", "lichtblickPanelTitle")
FOV_DEG = 45.0
VIEW_ASPECT = 1.6          # width / height the 3D panel is assumed to have (it takes 60 % of a wide window)
MARGIN = 1.1               # the map plus 10 %


def camera_distance(size: tuple[float, float], fovy_deg: float = FOV_DEG, aspect: float = VIEW_ASPECT) -> float:
    """Metres from the map for a top view (``perspective`` off) showing all of a ``size`` (W, H) map."""
    width, height = float(size[0]), float(size[1])
    need = max(height, width / aspect) * MARGIN
    return need / (2.0 * math.tan(math.radians(fovy_deg) / 2.0))


def sdk_layout(size: tuple[float, float], resolution: float = 1.0) -> fl.Layout:
    """The run's layout as the SDK's typed objects: the map in 3D, the robot table, the event log, arrivals
    over time and the coordinator's raw status."""
    width, height = float(size[0]), float(size[1])
    scene = fl.BaseRendererSceneUpdateTopicSettings(visible=True)
    three_d = fl.ThreeDeePanel(title="Map (frame map)", config=fl.ThreeDeeConfig(
        follow_tf=fx.FRAME, follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(
            perspective=False, distance=round(camera_distance(size), 3), phi=0.0, theta_offset=0.0,
            target=(0.0, 0.0, 0.0), target_offset=(width / 2.0, height / 2.0, 0.0),
            target_orientation=(0.0, 0.0, 0.0, 1.0), fovy=FOV_DEG, near=0.01, far=10.0 * max(width, height, 1.0)),
        scene=fl.BaseRendererSceneSettings(label_scale_factor=1.0, transforms=fl.BaseRendererTransforms(
            visible=True, show_label=False, axis_size=round(0.5 * resolution, 3), line_width=0.0)),
        topics={
            fx.MAP_TOPIC: fl.BaseRendererGridTopicSettings(
                visible=True, color_mode="gradient", color_field="blocked", gradient=("#ffffff00", "#505050ff"),
                min_value=0.0, max_value=100.0, frame_locked=False),
            fx.PLAN_TOPIC: scene, fx.TRAILS_TOPIC: scene, fx.ROBOTS_TOPIC: scene,
        },
        publish=fl.ThreeDeePublishSettings(type="point"),
    ))
    table = fl.TablePanel(title="Robots", config=fl.TableConfig(topic_path=f"{fx.ROBOT_TABLE_TOPIC}.robots"))
    log = fl.LogPanel(title="Events", config=fl.LogConfig(topic_to_render=fx.LOG_TOPIC, min_log_level=1,
                                                          search_terms=[]))
    plot = fl.PlotPanel(title="Arrivals", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{fx.STATUS_TOPIC}.{field}", enabled=True, timestamp_method="receiveTime",
                             label=field) for field in ("arrived", "assigned")],
        show_legend=True, legend_display="floating", show_x_axis_labels=True, show_y_axis_labels=True,
        is_synced=True, x_axis_val="timestamp", min_y_value=0))
    status = fl.RawMessagesPanel(title="Coordinator status", config=fl.RawMessagesConfig(
        topic_path=fx.STATUS_TOPIC, diff_enabled=False))
    side = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=2, content=table),
        fl.SplitItem(proportion=1.5, content=log),
        fl.SplitItem(proportion=1.5, content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=3, content=plot), fl.SplitItem(proportion=2, content=status)])),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d), fl.SplitItem(proportion=2, content=side)]), variables={})


_IDS = {"ThreeDee": "reform-map", "Table": "reform-robots", "Log": "reform-log", "Plot": "reform-arrivals",
        "RawMessages": "reform-status"}


def classic(layout: fl.Layout) -> dict:
    """The SDK layout in the classic import-layout JSON (``configById``, ``layout``, ``globalVariables``)."""
    sdk = json.loads(layout.to_json())             # the SDK's own names and shapes, unset fields left out
    config_by_id: dict[str, dict] = {}

    def panel_id(panel: dict) -> str:
        kind = panel["panelType"]
        pid = f"{CLASSIC_TYPE[kind]}!{_IDS[kind]}"
        if pid in config_by_id:
            raise ValueError(f"{pid}: one panel of each type")
        config = dict(panel.get("config") or {})
        if panel.get("title"):
            config.update({key: panel["title"] for key in TITLE_KEYS})
        config_by_id[pid] = config
        return pid

    def tree(node: dict):
        if node["type"] == "panel":
            return panel_id(node)
        if node["type"] != "split":
            raise ValueError(f"{node['type']}: only panels and splits have a classic form")
        items = node["items"]
        if len(items) == 1:
            return tree(items[0]["content"])
        first, rest = items[0], items[1:]
        share = first["proportion"] / (first["proportion"] + sum(i["proportion"] for i in rest))
        first_id = tree(first["content"])
        second = tree(rest[0]["content"]) if len(rest) == 1 else tree({**node, "items": rest})
        return {"direction": node["direction"], "first": first_id, "second": second,
                "splitPercentage": round(100.0 * share, 2)}

    mosaic = tree(sdk["content"])
    return {"configById": config_by_id, "globalVariables": sdk.get("variables") or {}, "userNodes": {},
            "playbackConfig": {"speed": 1}, "layout": mosaic}


def layout_for(size: tuple[float, float], resolution: float = 1.0) -> dict:
    """The classic layout JSON for a map of ``size`` (W, H) metres at ``resolution`` metres per cell."""
    return classic(sdk_layout(size, resolution))


def layout_for_setup(setup) -> dict:
    """The layout for a RunSetup's map."""
    return layout_for((float(setup.size[0]), float(setup.size[1])), float(setup.resolution))


def text(layout: dict) -> str:
    """The layout as the JSON file both apps import."""
    return json.dumps(layout, indent=2) + "\n"
