"""A Foxglove layout for replay.mcap: each replayed camera beside the policy's action and the OOD score over time.

Open replay.mcap in Foxglove (or Lichtblick), then Layouts > Import from file > DIR/foxglove_layout.json. The
layout is written for the topics the replay wrote, so every panel finds its data; docs/foxglove_layout.json is the
one for `s2r record`'s logs.
"""

from __future__ import annotations


def _plot(title: str, paths: list[str]) -> dict:
    return {"title": title, "paths": [{"value": p, "enabled": True, "timestampMethod": "receiveTime"}
                                      for p in paths], "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "isSynced": True, "xAxisVal": "timestamp"}


def _split(items: list, direction: str):
    """A Foxglove mosaic of panel ids, split evenly."""
    if len(items) == 1:
        return items[0]
    half = len(items) // 2
    return {"first": _split(items[:half], direction), "second": _split(items[half:], direction),
            "direction": direction, "splitPercentage": 100 * half / len(items)}


def layout(cameras: dict[str, tuple[str, str]], action_dims: int = 7) -> dict:
    """cameras: camera topic -> (its action topic, its OOD topic). One column per camera: the image over the OOD
    score and the actions."""
    panels, columns = {}, []
    for k, (cam, (act, ood)) in enumerate(sorted(cameras.items())):
        image, o, a = f"Image!cam{k}", f"Plot!ood{k}", f"Plot!action{k}"
        panels[image] = {"imageMode": {"imageTopic": cam}, "cameraState": {}}
        panels[o] = _plot(f"OOD score ({cam}): above 1 = further out than 99% of sim frames", [f"{ood}.ood"])
        panels[a] = _plot(f"policy action ({cam}), controller units", [f"{act}.action[{i}]" for i in range(action_dims)])
        columns.append({"first": image, "second": {"first": o, "second": a, "direction": "column"},
                        "direction": "column", "splitPercentage": 50})
    return {"configById": panels, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1.0},
            "layout": _split(columns, "row")}


def topics_of(layout_json: dict) -> set[str]:
    """Every topic a layout names (image topics and the topics of plotted paths)."""
    out = set()
    for cfg in layout_json["configById"].values():
        if "imageMode" in cfg:
            out.add(cfg["imageMode"]["imageTopic"])
        for p in cfg.get("paths", []):
            out.add(p["value"].split(".", 1)[0])
    return out
