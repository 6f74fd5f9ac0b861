"""The visualizer: its kinematics against MuJoCo, its markers in a recorded bag (read by rosbags) and
through ``replay``, and its refusal of bad input."""
from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
import time

import matplotlib.image as plt_image
import mujoco
import numpy as np
import pytest
import yaml
from bag_helpers import read_rosbags
from conftest import REPO, wait_for
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosnode import TestNode
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from g2p_common.leg_geometry import LegGeometry, TendonRouting, foot_positions, leg_points, tendon_paths
from g2p_common.names import JOINT_NAMES, LEGS, TENDON_NAMES, TENDONS_PER_LEG
from g2p_common.timeutil import ns_to_stamp, stamp_to_ns
from g2p_learner import visualizer_render
from g2p_learner.markers import (
    NS_ACTUAL,
    NS_DESIRED,
    NS_FEET,
    NS_TENDONS,
    MarkerScene,
    SceneSettings,
    feet_of,
    markers_by_key,
    points_of,
    tension_rgba,
)
from g2p_learner.visualizer_node import VisualizerConfig, validate_visualizer_config
from g2p_msgs.msg import QuadKinematics, TendonState, TrialResult

PY = sys.executable
CFG = REPO / "config"
SIM = ["-p", "use_sim_time:=true"]
MODEL = REPO / "quad_sim_driver" / "quad_sim_driver" / "assets" / "quad.xml"
RELIABLE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _random_angles(rng: np.random.Generator, n: int) -> np.ndarray:
    q = np.empty((n, 8))
    q[:, 0::2] = rng.uniform(-0.9, 0.9, (n, 4))
    q[:, 1::2] = rng.uniform(-0.05, 1.8, (n, 4))
    return q


# ------------------------------------------------------------------------------------- pure
def test_forward_kinematics_and_tendon_points_are_mujocos():
    model = mujoco.MjModel.from_xml_path(str(MODEL))
    data = mujoco.MjData(model)
    foot_geom = {}
    for leg in LEGS:
        shank = model.body(f"{leg}_shank").id
        foot_geom[leg] = next(g for g in range(model.ngeom) if model.geom_bodyid[g] == shank
                              and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE)
    routing = TendonRouting()
    worst = 0.0
    for q in _random_angles(np.random.default_rng(7), 50):
        for j, name in enumerate(JOINT_NAMES):
            data.joint(name).qpos[0] = q[j]
        mujoco.mj_kinematics(model, data)
        pts = leg_points(q)
        paths = tendon_paths(q)
        assert np.array_equal(np.concatenate(paths), routing.points(q))
        for i, leg in enumerate(LEGS):
            mj = (data.body(f"{leg}_thigh").xpos, data.body(f"{leg}_shank").xpos, data.geom_xpos[foot_geom[leg]])
            worst = max(worst, *(np.abs(a - b).max() for a, b in zip(mj, pts[i], strict=True)))
            for j, m in enumerate(TENDONS_PER_LEG):
                path = paths[3 * i + j]
                sites = {0: "spool", 1: "eyelet", len(path) - 1: "attach"} | ({3: "via"} if m != "m1" else {})
                for k, site in sites.items():
                    worst = max(worst, np.abs(data.site(f"{leg}_{m}_{site}").xpos - path[k]).max())
    assert worst < 1e-12, worst


def test_geometry_overrides_move_the_legs():
    q = _random_angles(np.random.default_rng(1), 1)[0]
    hips = np.arange(12, dtype=float) / 10
    g = LegGeometry(hip_positions_m=tuple(hips), thigh_length_m=0.2, shank_length_m=0.3)
    feet = foot_positions(q, g)
    assert np.allclose(np.linalg.norm(leg_points(q, g)[:, 1] - hips.reshape(4, 3), axis=1), 0.2)
    assert np.allclose(np.linalg.norm(feet - leg_points(q, g)[:, 1], axis=1), 0.3)
    # The report's planar convention: x from the hip towards the front, z up.
    x = -(0.2 * np.sin(q[0]) + 0.3 * np.sin(q[0] - q[1]))
    assert feet[0, 0] - hips[0] == pytest.approx(x, abs=1e-15)
    for bad in ({"thigh_length_m": 0.0}, {"shank_length_m": float("nan")}, {"hip_positions_m": (0.0,) * 11}):
        with pytest.raises(ValueError):
            validate_visualizer_config(VisualizerConfig(**bad))


def test_scene_draws_fk_paths_and_tension_colours():
    scene = MarkerScene(LegGeometry(), SceneSettings(sample_period_s=0.01, path_every=1, path_points=50))
    rng = np.random.default_rng(3)
    qs = _random_angles(rng, 120)
    tension = np.linspace(0.0, 12.0, 12)
    scene.set_tensions(tension)
    for k, q in enumerate(qs):
        ns = k * 10_000_000
        scene.add_desired(ns, q[::-1].copy())
        assert scene.due(ns)
        msg = scene.update(ns, q, window_s=0.5)
        assert np.array_equal(feet_of(msg), foot_positions(q))
        assert all(m.header.frame_id == "quad" and stamp_to_ns(m.header.stamp) == ns for m in msg.markers)
    by = markers_by_key(msg)
    # 0.5 s of 10 ms samples, thinned to 50 points, newest last.
    actual = points_of(by[(NS_ACTUAL, 1)])
    assert len(actual) == 50 and np.array_equal(actual[-1], foot_positions(qs[-1])[1])
    assert np.array_equal(points_of(by[(NS_DESIRED, 2)])[-1], foot_positions(qs[-1][::-1].copy())[2])
    colours = by[(NS_TENDONS, 0)].colors
    assert (colours[0].r, colours[0].g, colours[0].b) == pytest.approx(tension_rgba(0.0, 10.0)[:3])
    assert (colours[-1].r, colours[-1].g, colours[-1].b) == pytest.approx((0.85, 0.05, 0.05))
    # Not due twice in one sample period; no desired for a cycle: the desired path is deleted.
    assert not scene.due(len(qs) * 10_000_000 - 5_000_000)
    for k in range(len(qs), len(qs) + 60):
        assert scene.due(k * 10_000_000)
        msg = scene.update(k * 10_000_000, qs[0], window_s=0.5)
    by = markers_by_key(msg)
    assert by[(NS_DESIRED, 0)].action == Marker.DELETE and by[(NS_ACTUAL, 0)].action == Marker.ADD
    # Time going back (a replay from the start) starts the paths afresh.
    assert scene.due(0)
    msg = scene.update(0, qs[0], window_s=0.5)
    assert markers_by_key(msg)[(NS_ACTUAL, 0)].action == Marker.DELETE


# -------------------------------------------------------------------------------- the node
def _joint_state(stamp_ns: int, q, names=JOINT_NAMES) -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(names)
    msg.position = [float(v) for v in q]
    return msg


@pytest.mark.ros
def test_node_refuses_bad_input_with_a_count_and_keeps_drawing(procs, tmp_path):
    vis = procs.start([PY, "-m", "g2p_learner.visualizer_node", "--ros-args", "-p", "rate_hz:=100.0",
                       "-p", "path_every:=1", "-p", "trail_s:=1.0"], name="visualizer")
    rng = np.random.default_rng(5)
    good = _random_angles(rng, 40)
    got: list[MarkerArray] = []
    with TestNode("vis_probe") as tn:
        js = tn.node.create_publisher(JointState, "/quad/joint_states", RELIABLE)
        ts = tn.node.create_publisher(TendonState, "/quad/tendon_state", RELIABLE)
        des = tn.node.create_publisher(QuadKinematics, "/g2p/desired", RELIABLE)
        tn.node.create_subscription(MarkerArray, "/quad/markers", got.append, RELIABLE)
        wait_for(lambda: js.get_subscription_count() and des.get_subscription_count()
                 and ts.get_subscription_count() and tn.node.count_publishers("/quad/markers"), 60,
                 "the visualizer's endpoints")
        time.sleep(0.5)

        def send(k: int, q, names=JOINT_NAMES, tension=None, desired=None) -> None:
            ns = k * 10_000_000
            if tension is not None:
                t = TendonState(names=list(TENDON_NAMES), tension=[float(v) for v in tension])
                t.header.stamp = ns_to_stamp(ns)
                ts.publish(t)
            if desired is not None:
                d = QuadKinematics(joint_names=list(JOINT_NAMES), position=[float(v) for v in desired])
                d.header.stamp = ns_to_stamp(ns)
                des.publish(d)
            js.publish(_joint_state(ns, q, names))
            time.sleep(0.01)

        for k in range(20):
            send(k, good[k], tension=np.full(12, 10.0), desired=good[k])
        bad_q = good[20].copy()
        bad_q[3] = float("nan")
        send(20, bad_q)                                    # NaN
        send(21, good[21][:7])                             # 7 angles
        send(22, good[22], names=[*JOINT_NAMES[:7], "tail"])  # not the robot's joints
        send(23, good[23], tension=[1.0] * 11, desired=[0.0] * 7)  # 11 tensions, 7 desired angles
        js.publish(b"\x00\x01\x00\x00\x07")                      # bytes that are no joint state
        time.sleep(0.01)
        for k in range(24, 40):
            send(k, good[k], tension=np.full(12, 0.0))
        wait_for(lambda: got and stamp_to_ns(got[-1].markers[0].header.stamp) == 39 * 10_000_000, 30,
                 "the markers of the last joint state")
    assert procs.stop(vis) == 0
    log = procs.output(vis)
    assert "joint_states message refused (1 so far): joint positions: 1 value(s) are NaN or infinite" in log, log
    assert "refused: joint_states 4, tendon_state 1, desired 1" in log, log
    drawn = {stamp_to_ns(m.markers[0].header.stamp) // 10_000_000: m for m in got}
    assert not set(drawn) & {20, 21, 22}
    assert len(drawn) >= 30, sorted(drawn)  # the input is best effort: allow a few lost on a loaded machine
    for k, msg in drawn.items():
        assert np.array_equal(feet_of(msg), foot_positions(good[k]))
    last = markers_by_key(drawn[max(drawn)])
    assert last[(NS_TENDONS, 0)].colors[0].b == pytest.approx(1.0)  # 0 N: blue, the 11 tensions were refused
    desired = points_of(last[(NS_DESIRED, 0)])
    assert np.array_equal(desired[-1], foot_positions(good[19])[0])


@pytest.mark.ros
@pytest.mark.slow
def test_markers_of_a_lockstep_run_decode_in_rosbags_and_are_fk_of_the_angles(procs, tmp_path):
    bag = tmp_path / "bag"
    topics = "[/quad/joint_states, /quad/tendon_state, /quad/markers]"
    rec = procs.start([PY, "-m", "g2p_learner.recorder_node", "--ros-args", "--params-file",
                       str(CFG / "recorder.yaml"), *SIM, "-p", f"output:={bag}", "-p", f"topics:={topics}"],
                      name="recorder")
    vis = procs.start([PY, "-m", "g2p_learner.visualizer_node", "--ros-args", "--params-file",
                       str(CFG / "visualizer.yaml"), *SIM], name="visualizer")
    others = [
        procs.start([PY, "-m", "quad_sim_driver.sim_driver_node", "--ros-args", "--params-file",
                     str(CFG / "sim_driver.yaml"), "-p", "clock_mode:=lockstep"], name="sim_driver"),
        procs.start([PY, "-m", "quad_hw_bridge.tension_controller_node", "--ros-args", "--params-file",
                     str(CFG / "tension_controller.yaml"), *SIM], name="tension_controller"),
        procs.start([PY, "-m", "g2p_learner.learner_node", "--ros-args", "--params-file",
                     str(CFG / "learner.yaml"), *SIM, "-p", f"checkpoint_dir:={tmp_path / 'ck'}"], name="learner"),
    ]
    with TestNode("vis_watch") as tn:
        seen: list[int] = []
        tn.node.create_subscription(MarkerArray, "/quad/markers",
                                    lambda m: seen.append(stamp_to_ns(m.markers[0].header.stamp)), RELIABLE)
        wait_for(lambda: len(seen) >= 60, 120, "two seconds of robot time of markers")
    for p in (*others, vis):
        procs.stop(p)
    assert procs.stop(rec) == 0, procs.output(rec)

    msgs, counts, types = read_rosbags(bag)
    assert types["/quad/markers"] == "visualization_msgs/msg/MarkerArray"
    angles = {stamp_to_ns(m.header.stamp): np.asarray(m.position) for m in msgs["/quad/joint_states"]}
    markers = msgs["/quad/markers"]
    assert len(markers) >= 60 and counts["/quad/markers"] == len(markers)
    stamps = [stamp_to_ns(m.markers[0].header.stamp) for m in markers]
    period_ns = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
    # On a grid of 30 Hz of robot time the stamps fall on 10 ms ticks: the span of the markers
    # recorded may be a tick short of a whole number of grid periods.
    tick_ns = 10_000_000
    assert 1e9 / 30 - tick_ns / (len(stamps) - 1) <= period_ns < 1.1e9 / 30, \
        "30 Hz of robot time (a few lost on a loaded machine)"
    assert np.diff(stamps).min() >= 1e9 / 30 - 10_000_000, "never two within a sample period less a tick"
    # The recorder records from the moment it has matched the driver: on a loaded machine the
    # visualizer may draw the first ticks' states before the recorder hears them. Every marker
    # from the first joint state recorded on has its joint state in the bag.
    first = min(angles)
    early = [s for s in stamps if s < first]
    assert len(early) <= 5 and early == stamps[:len(early)], (early, first)
    worst = 0.0
    for m in markers:
        assert {mk.header.frame_id for mk in m.markers} == {"quad"}
        stamp = stamp_to_ns(m.markers[0].header.stamp)
        if stamp < first:
            continue
        feet = next(points_of(mk) for mk in m.markers if mk.ns == NS_FEET)
        worst = max(worst, np.abs(feet - foot_positions(angles[stamp])).max())
    assert worst <= 1e-9, worst
    assert any(mk.ns == NS_ACTUAL for m in markers for mk in m.markers), "the foot trails are recorded"

    # The renderer draws the last state, the one rosbags read last.
    snap = visualizer_render.snapshot(bag)
    assert snap.stamp_ns == stamps[-1]
    assert np.array_equal(points_of(snap.markers[(NS_FEET, 0)]), foot_positions(angles[stamps[-1]]))
    png = visualizer_render.render(snap, tmp_path / "markers.png")
    img = plt_image.imread(png)
    assert img.shape[0] > 300 and float(np.std(img[..., :3])) > 0.02, "the picture is blank"

    # The same joint states played back through replay give the same markers.
    replayed: list[MarkerArray] = []
    vis2 = procs.start([PY, "-m", "g2p_learner.visualizer_node"], name="visualizer_replay")
    with TestNode("vis_replay") as tn:
        tn.node.create_subscription(MarkerArray, "/quad/markers", replayed.append, RELIABLE)
        wait_for(lambda: tn.node.count_publishers("/quad/markers"), 60, "the visualizer")
        wait_for(lambda: tn.node.count_subscribers("/quad/joint_states"), 60, "the visualizer's subscription")
        play = procs.start([PY, "-m", "g2p_learner.replay_node", "--ros-args", "-p", f"bag:={bag}",
                            "-p", "topics:=[/quad/joint_states, /quad/tendon_state]", "-p", "rate:=2.0",
                            "-p", "wait_for_subscribers:=true", "-p", "delay:=0.5"],
                           name="replay")
        wait_for(lambda: play.poll() is not None, 120, "the replay to finish")
        time.sleep(0.5)
    assert play.returncode == 0, procs.output(play)
    procs.stop(vis2)
    assert len(replayed) >= len(markers) // 2, (len(replayed), len(markers))
    for m in replayed:
        stamp = stamp_to_ns(m.markers[0].header.stamp)
        assert np.array_equal(feet_of(m), foot_positions(angles[stamp]))


def test_visualizer_yaml_matches_the_defaults():
    params = yaml.safe_load((CFG / "visualizer.yaml").read_text())["visualizer"]["ros__parameters"]
    defaults = VisualizerConfig()
    assert set(params) == {f.name for f in dataclasses.fields(defaults)}
    for name, value in params.items():
        assert (tuple(value) if isinstance(value, list) else value) == getattr(defaults, name), name
    validate_visualizer_config(defaults)


# ------------------------------------------------------------------------- Foxglove layout
LAYOUT_TOPICS = {"/quad/markers": MarkerArray, "/quad/joint_states": JointState, "/quad/tendon_state": TendonState,
                 "/g2p/desired": QuadKinematics, "/g2p/trial_result": TrialResult}
_PATH = re.compile(r"^(/[a-z0-9_/]+)\.([a-z_]+)(?:\[(\d+)\])?$")


def _panel_ids(node, configs) -> list[str]:
    if isinstance(node, str):
        return [node, *(i for tab in configs[node].get("tabs", []) for i in _panel_ids(tab["layout"], configs))]
    return _panel_ids(node["first"], configs) + _panel_ids(node["second"], configs)


def test_foxglove_layout_panels_and_topics_exist():
    layout = json.loads((CFG / "foxglove_layout.json").read_text())
    configs = layout["configById"]
    ids = _panel_ids(layout["layout"], configs)
    assert sorted(ids) == sorted(configs), "every panel is placed once and configured"
    kinds = {i.split("!")[0] for i in ids}
    assert {"3D", "Plot", "Tab"} <= kinds
    three_d = configs["3D!quad"]
    assert three_d["followTf"] == VisualizerConfig().frame_id and three_d["topics"]["/quad/markers"]["visible"]
    paths = [p["value"] for c in configs.values() for p in c.get("paths", [])]
    paths += [c["topicPath"] for c in configs.values() if "topicPath" in c]
    paths += [c["xAxisPath"]["value"] for c in configs.values() if "xAxisPath" in c]
    named = set(three_d["topics"])
    for path in paths:
        if path in LAYOUT_TOPICS:
            named.add(path)
            continue
        m = _PATH.match(path)
        assert m, f"unexpected message path {path}"
        topic, fld, index = m.groups()
        named.add(topic)
        assert fld in LAYOUT_TOPICS[topic].get_fields_and_field_types(), path
        limit = {"position": len(JOINT_NAMES), "rmse": len(JOINT_NAMES), "tension": len(TENDON_NAMES)}
        assert index is None or int(index) < limit[fld], path
    assert named == set(LAYOUT_TOPICS), "the layout shows each of the robot's topics"
    plotted = {p["value"] for c in configs.values() for p in c.get("paths", [])}
    for j in range(len(JOINT_NAMES)):
        assert {f"/g2p/desired.position[{j}]", f"/quad/joint_states.position[{j}]"} <= plotted
    assert {f"/quad/tendon_state.tension[{k}]" for k in range(len(TENDON_NAMES))} <= plotted
    assert "/g2p/trial_result.rmse_mean" in plotted


def test_render_says_why_without_markers(tmp_path, capsys):
    assert visualizer_render.main([str(tmp_path / "nothing"), "--out", str(tmp_path / "x.png")]) == 1
    assert "visualizer_render:" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


@pytest.mark.ros
def test_node_refuses_bad_geometry_at_start(procs):
    vis = procs.start([PY, "-m", "g2p_learner.visualizer_node", "--ros-args", "-p", "thigh_length_m:=-0.1"],
                      name="visualizer")
    assert vis.wait(60) == 2
    assert "thigh_length_m must be a length in (0, 10) m, got -0.1" in procs.output(vis)


def test_markers_are_paced_on_a_grid_of_robot_time():
    scene = MarkerScene(LegGeometry(), SceneSettings(sample_period_s=1 / 30))
    q = np.zeros(8)
    drawn = []
    for k in range(301):  # 3 s of 10 ms ticks
        if scene.due(k * 10_000_000):
            scene.update(k * 10_000_000, q, window_s=1.0)
            drawn.append(k)
    assert len(drawn) == 91, drawn  # 30 Hz, not one every fourth tick (25 Hz)
    assert set(np.diff(drawn)) == {3, 4}
    # After a gap (the simulation paused) the grid starts again at the next state.
    assert scene.due(10_000_000_000)
    scene.update(10_000_000_000, q, window_s=1.0)
    assert not scene.due(10_030_000_000) and scene.due(10_040_000_000)


@pytest.mark.parametrize(("args", "env", "want"), [([], {}, "True"), (["--no-markers"], {}, "False"),
                                                  ([], {"G2P_MARKERS": "false"}, "False")])
def test_experiment_records_markers_unless_told_not_to(args, env, want):
    script = f"""
        set -euo pipefail
        source "{REPO}/scripts/lib/common.sh"; source "{REPO}/scripts/lib/experiment.sh"
        g2p_exp_parse_args "$@"
        eval "$("{PY}" -m g2p_learner.experiment shell --config "{CFG}/experiment.yaml" "${{G2P_SETS[@]/#/--set=}}")"
        echo "markers=$G2P_MARKERS"
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith("G2P_")} | env
    out = subprocess.run(["bash", "-c", script, "_", *args], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == f"markers={want}"


def test_render_picks_a_moment_of_the_last_trial(tmp_path):
    from rclpy.serialization import serialize_message

    from g2p_learner.bag_writer import BagWriter

    scene = MarkerScene(LegGeometry(), SceneSettings())
    writer = BagWriter(tmp_path / "bag")
    writer.add_topic("/quad/markers", "visualization_msgs/msg/MarkerArray")
    q = _random_angles(np.random.default_rng(2), 1001)
    for k in range(1001):  # 10 s of 10 ms ticks; trials from 1 to 3 s and from 5 to 7 s
        ns = k * 10_000_000
        if 100 <= k < 300 or 500 <= k < 700:
            scene.add_desired(ns, q[k])
        if scene.due(ns):
            writer.write("/quad/markers", serialize_message(scene.update(ns, q[k], window_s=1.0)), ns)
    writer.close()
    snap = visualizer_render.snapshot(tmp_path / "bag")
    assert 5.4e9 <= snap.stamp_ns <= 6.1e9, snap.stamp_ns  # a second before the paths last grew (~7 s)
    assert snap.desired_ends() is not None
    assert np.array_equal(points_of(snap.markers[(NS_FEET, 0)]), foot_positions(q[snap.stamp_ns // 10_000_000]))
    early = visualizer_render.snapshot(tmp_path / "bag", time_s=0.5)
    assert early.stamp_ns <= 0.5e9 and early.desired_ends() is None
