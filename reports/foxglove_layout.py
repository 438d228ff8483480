"""The Foxglove layout shipped with every MCAP (``reports/layouts/jetcub.json``).

Format: the JSON that Foxglove's "Import layout from file…" reads and "Export layout" writes
(``configById`` panel settings, ``layout`` mosaic tree). Panels: a 3D view following the robot
(``/tf`` stick figure frames, ``/thrust`` arrows and stick figure), plots of the attitude against
its reference, the CoM error, the thrusts, Lemma 1's V and V̇ and the feasibility margins, the
``/verdicts`` log and the raw ``/qp`` messages.

``python -m reports.foxglove_layout`` rewrites the shipped file from :func:`build_layout`; a
test checks the two agree.
"""

from __future__ import annotations

import json
from pathlib import Path

LAYOUT_PATH = Path(__file__).with_name("layouts") / "jetcub.json"


def _series(path: str, label: str, color: str | None = None) -> dict:
    s = {"value": path, "enabled": True, "timestampMethod": "receiveTime", "label": label}
    if color:
        s["color"] = color
    return s


def _plot(title: str, series: list[dict]) -> dict:
    return {"paths": series, "showXAxisLabels": True, "showYAxisLabels": True, "showLegend": True,
           "legendDisplay": "floating", "showPlotValuesInLegend": False, "isSynced": True,
           "xAxisVal": "timestamp", "sidebarDimension": 240, "foxglovePanelTitle": title}


def build_layout() -> dict:
    """The layout as a dict (deterministic)."""
    three_d = {
        "cameraState": {"distance": 5.5, "perspective": True, "phi": 65.0, "thetaOffset": 45.0,
                        "targetOffset": [0.0, 0.0, 0.0], "target": [0.0, 0.0, 0.0],
                        "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.05, "far": 5000.0},
        "followMode": "follow-position", "followTf": "root_link",
        "scene": {"enableStats": False, "transforms": {"showLabel": False, "axisScale": 0.3}},
        "transforms": {}, "topics": {"/thrust": {"visible": True}, "/tf": {"visible": True}},
        "layers": {"grid": {"visible": True, "frameLocked": True, "label": "Grid", "instanceId": "grid",
                            "layerId": "foxglove.Grid", "frameId": "world", "size": 20, "divisions": 20,
                            "lineWidth": 1, "color": "#248effff", "position": [0, 0, 0], "rotation": [0, 0, 0]}},
        "publish": {"type": "point", "poseTopic": "/move_base_simple/goal", "pointTopic": "/clicked_point",
                    "poseEstimateTopic": "/initialpose", "poseEstimateXDeviation": 0.5,
                    "poseEstimateYDeviation": 0.5, "poseEstimateThetaDeviation": 0.26179939},
        "imageMode": {}, "foxglovePanelTitle": "Robot (stick figure), thrust arrows",
    }
    config = {
        "3D!jetcub": three_d,
        "Plot!attitude": _plot("Attitude [deg]: actual vs reference", [
            _series("/attitude.roll", "roll", "#1f77b4"), _series("/attitude.roll_ref", "roll ref", "#aec7e8"),
            _series("/attitude.pitch", "pitch", "#d62728"), _series("/attitude.pitch_ref", "pitch ref", "#ff9896"),
            _series("/attitude.yaw", "yaw", "#2ca02c"), _series("/attitude.yaw_ref", "yaw ref", "#98df8a")]),
        "Plot!com": _plot("CoM error [m]", [_series(f"/state/com.com_error[{i}]", ax) for i, ax in enumerate("xyz")]),
        "Plot!thrust": _plot("Thrusts T [N]", [_series(f"/state/thrust.T[{k}]", f"T{k}") for k in range(4)]),
        "Plot!lemma1": _plot("Lemma 1: V, V̇", [_series("/lemma1.V", "V"), _series("/lemma1.Vdot", "V̇ (22)"),
                                               _series("/lemma1.Vdot_closed", "V̇ (23)")]),
        "Plot!feasibility": _plot("σ_min [A B̄], σ(J̄ω^s)", [
            _series("/feasibility.sigma_A_Bbar[5]", "σ_min [A B̄]"),
            _series("/feasibility.sigma_Jw[0]", "σ1 J̄ω"), _series("/feasibility.sigma_Jw[1]", "σ2 J̄ω"),
            _series("/feasibility.sigma_Jw[2]", "σ3 J̄ω")]),
        "Log!verdicts": {"searchTerms": [], "minLogLevel": 1, "topicToRender": "/verdicts",
                         "foxglovePanelTitle": "Verdicts"},
        "RawMessages!qp": {"topicPath": "/qp", "diffTopicPath": "", "diffMethod": "custom", "diffEnabled": False,
                           "showFullMessageForDiff": False, "expansion": "all", "foxglovePanelTitle": "QP"},
    }
    layout = {
        "direction": "row", "splitPercentage": 42,
        "first": {"direction": "column", "splitPercentage": 70, "first": "3D!jetcub",
                  "second": {"direction": "row", "first": "Log!verdicts", "second": "RawMessages!qp",
                             "splitPercentage": 65}},
        "second": {"direction": "column", "splitPercentage": 50,
                   "first": {"direction": "column", "first": "Plot!attitude",
                             "second": {"direction": "row", "first": "Plot!com", "second": "Plot!thrust"},
                             "splitPercentage": 55},
                   "second": {"direction": "row", "first": "Plot!lemma1", "second": "Plot!feasibility"}},
    }
    return {"configById": config, "globalVariables": {}, "userNodes": {}, "playbackConfig": {"speed": 1},
            "layout": layout}


def layout_json() -> str:
    """:func:`build_layout` as the text of the shipped file."""
    return json.dumps(build_layout(), indent=2, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    from .atomic import atomic_write_text

    print(atomic_write_text(LAYOUT_PATH, layout_json()))
