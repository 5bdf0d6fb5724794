"""``report --markers``: the plant's visualization/markers of a log, found at the asked times and
drawn (hexapod_sim.scene)."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from hexapod_kinematics.geometry import load_preset
from hexapod_sim import report, scene
from hexapod_sim.mcap_log import LogWriter
from hexapod_sim.ros.markers import MarkerBuilder

NS = 1_000_000_000


def _log(path, heights=(0.53, 0.54, 0.55)):
    g = load_preset('inria_left_hand').geometry
    builder = MarkerBuilder(g.base_points, g.platform_points, 0.012, 0.25)
    with LogWriter(path) as w:
        w.add_channel('/hexapod/visualization/markers', 'visualization_msgs/msg/MarkerArray')
        for i, z in enumerate(heights):
            t = (10 + i) * NS
            data = builder.encode(t, np.array([0.0, 0.0, z]), np.eye(3))
            w.write('/hexapod/visualization/markers', t, data)
    return path


def test_the_frames_nearest_to_the_asked_times_are_drawn(tmp_path):
    log = _log(tmp_path / 'm.mcap')
    frames = scene.marker_frames(log, [0.1, 1.9])
    assert [t for t, _ in frames] == [0.0, 2.0]
    markers = frames[1][1]
    assert [m.ns for m in markers] == ['base', 'platform', 'cylinders', 'rods']
    assert {m.header.frame_id for m in markers} == {'hexapod_base'}
    platform = np.array([(p.x, p.y, p.z) for p in markers[1].points])
    assert_allclose(platform[:, 2], 0.55)  # the pose of that message
    assert len(scene.marker_frames(log, None, count=3)) == 3


def test_report_writes_the_scene_and_refuses_a_log_without_markers(tmp_path, capsys):
    log = _log(tmp_path / 'm.mcap')
    png = tmp_path / 'scene.png'
    assert report.main([str(log), '--no-png', '--markers', str(png), '--markers-at', '0,2']) == 0
    import matplotlib.image

    img = matplotlib.image.imread(png)
    assert img.ndim == 3 and img.shape[1] > 1.5 * img.shape[0]  # two views side by side
    empty = tmp_path / 'empty.mcap'
    with LogWriter(empty) as w:
        w.add_channel('/hexapod/platform/pose_truth', 'geometry_msgs/msg/PoseStamped')
    assert report.main([str(empty), '--no-png', '--markers', str(png)]) == 2
    assert 'no /hexapod/visualization/markers' in capsys.readouterr().err
