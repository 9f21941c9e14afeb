"""The Foxglove layout of docs/foxglove_layout.json, built with the SDK's ``foxglove.layouts``.

Regenerate after changing it (a test checks the file is current)::

    python -m launch_scripts.foxglove_layout > docs/foxglove_layout.json

Left: a 3-D panel in ``map`` following ``base_link``: occupancy at flight height, occupied
voxels coloured by ``class_id``, the chosen path, the candidates coloured by score, the
ground-truth and the localized objects, the camera frustum (``/camera/camera_info`` in
``camera_optical_frame``, placed by ``/tf``). Right: colour, depth and class images; the
mapper's rendered ("hallucinated") colour and uncertainty; a plot of the planner's
per-modality predictive information from ``/diagnostics``; the diagnostics summary.
"""

from __future__ import annotations

import json
import sys
from typing import Any

from ap_msgs_py import topics
from ap_msgs_py.frames import BASE_FRAME, MAP_FRAME

__all__ = ["build_layout", "layout_json"]

PI_KEYS = ("best_pi", "pi_rgb", "pi_depth", "pi_semantic", "pi_occupancy")
"""Planner figures plotted (``/diagnostics`` status ``ap_planner``)."""


def _image(fl: Any, topic: str, title: str, **mode: Any) -> Any:
    return fl.ImagePanel(
        title=title,
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic=topic, **mode)),
    )


def build_layout() -> Any:
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl

    three_d = fl.ThreeDeePanel(
        title="map",
        config=fl.ThreeDeeConfig(
            fixed_frame=MAP_FRAME,
            follow_tf=BASE_FRAME,
            follow_mode="follow-position",
            camera_state=fl.ThreeDeeCameraState(distance=12.0, phi=55.0, perspective=True),
            transforms=None,
            topics={
                topics.OCCUPANCY: fl.BaseRendererRosOccupancyGridTopicSettings(
                    visible=True, color_mode="map", alpha=0.6, draw_behind=True),
                topics.VOXELS: fl.BaseRendererPointCloudTopicSettings(
                    visible=True, point_shape="cube", cube_size=0.2, color_mode="colormap",
                    color_field="class_id", color_map="turbo"),
                topics.PATH: fl.BaseRendererPosesTopicSettings(visible=True, type="line",
                                                                line_width=0.05),
                topics.CANDIDATES: fl.BaseRendererRosMarkerTopicSettings(visible=True),
                topics.GT_OBJECTS: fl.BaseRendererRosMarkerTopicSettings(visible=True),
                topics.OBJECTS: fl.BaseRendererRosMarkerTopicSettings(visible=True),
                topics.CAMERA_INFO: fl.BaseRendererCameraTopicSettings(
                    visible=True, distance=0.6, color="#ffbf00"),
                topics.CAMERA_POSE: fl.BaseRendererPoseTopicSettings(visible=False),
            },
        ),
    )
    depth_range = {"color_mode": "colormap", "color_map": "turbo", "min_value": 0.0,
                   "max_value": 8.0}
    images = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=_image(fl, topics.COLOR, "colour")),
            fl.SplitItem(content=_image(fl, topics.DEPTH, "depth (m)", **depth_range)),
            fl.SplitItem(content=_image(fl, topics.SEMANTIC, "class id", color_mode="colormap",
                                        color_map="turbo", min_value=0.0, max_value=40.0)),
        ])),
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(content=_image(fl, topics.RENDER_IMAGE_COLOR, "NeRF render")),
            fl.SplitItem(content=_image(fl, topics.RENDER_IMAGE_UNCERTAINTY, "NeRF uncertainty",
                                        color_mode="colormap", color_map="turbo")),
        ])),
        fl.SplitItem(content=fl.PlotPanel(
            title="predictive information per modality",
            config=fl.PlotConfig(
                paths=[
                    fl.PlotSeries(
                        value=(f'{topics.DIAGNOSTICS}.status[:]{{name=="ap_planner"}}'
                               f'.values[:]{{key=="{key}"}}.value'),
                        label=key,
                        timestamp_method="receiveTime",
                    )
                    for key in PI_KEYS
                ],
                show_legend=True,
                x_axis_val="timestamp",
            ),
        )),
        fl.SplitItem(proportion=0.6, content=fl.DiagnosticsSummaryPanel(title="nodes")),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=images),
    ]))


def layout_json() -> str:
    """The layout as indented JSON text (what docs/foxglove_layout.json holds)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=1) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())
