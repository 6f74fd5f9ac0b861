"""The MJCF model of the tendon-driven quadruped, generated from one table of dimensions.

The committed model file ``assets/quad.xml`` is the output of :func:`build_mjcf` with the
defaults of :class:`QuadDimensions`; regenerate it after changing a number here with::

    python -m quad_sim_driver.model --write

(a test checks that the committed file matches). Where each number comes from is written in
the package README.

Geometry, per leg (the four legs are planar, in the sagittal x-z plane, beside the chassis):

- The hip hinge sits on the chassis, the knee hinge at the end of the thigh. Fore and hind
  legs are mirror images about the chassis' middle: both knees bend inward (the knee points
  towards the middle of the body). All joints share one sign convention: positive = flexion.
  Hip flexion swings the thigh towards the body's middle; knee flexion swings the shank the
  other way (outward), so the knee folds towards the middle.
- Each tendon is a nylon cable from a motor spool on the chassis, through an eyelet on the
  chassis above the hip, down to a leg segment, wrapping over a cylinder at the hip (on the
  chassis) and, for the two-joint tendons, one at the knee (on the thigh). m0 runs on the
  outward side of both joints (hip extension, knee flexion), m1 on the inward side of the
  hip to the thigh (hip flexion only), m2 on the outward side of the hip and the inward side
  of the knee (extension of both). Moment arms come from this geometry and change with the
  angles where a cable leaves its cylinder. The eyelet keeps the spool's pull 1:1 with the
  cable whatever the pose.
- Each motor is a spool body on a vertical slide joint in the chassis: the slide position is
  the cable reeled in (m), its armature the rotor and spool inertia reflected to the cable,
  its friction the motor's brushes and bearings. The motor force (N) acts on the slide. The
  cable is a spatial tendon with a length limit (its physical length): it goes slack when
  shorter and pulls, with a little stretch set by the limit's solref, when taut.
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from g2p_common.names import JOINTS_PER_LEG, LEGS, TENDONS_PER_LEG

ASSET_DIR = Path(__file__).resolve().parent / "assets"
MODEL_PATH = ASSET_DIR / "quad.xml"
REFERENCE_MODEL_PATH = ASSET_DIR / "quad_reference.xml"
"""The same robot at a 1 ms step with MuJoCo's island discovery on, kept to check quad.xml against."""
REFERENCE_PHYSICS_DT_S = 0.001
"""The physics step quad_reference.xml is run at (s)."""


@dataclass(frozen=True)
class QuadDimensions:
    """Every number of the model, in SI units (m, kg, s, N). See the package README."""

    # Chassis (fixed to the world) and leg placement.
    chassis_half_size_m: tuple[float, float, float] = (0.12, 0.05, 0.02)
    chassis_height_m: float = 0.35
    hip_x_m: float = 0.09
    hip_y_m: float = 0.075
    # Segments: printed PLA links with a bearing, screws and (shank) a rubber foot.
    thigh_length_m: float = 0.10
    thigh_mass_kg: float = 0.035
    shank_length_m: float = 0.11
    shank_mass_kg: float = 0.024
    segment_radius_m: float = 0.008
    # Joints: hard stops (rad) as fixed for every engineer, damping (N m s/rad), Coulomb
    # friction (N m) of printed plain bearings.
    hip_range_rad: tuple[float, float] = (-0.9, 0.9)
    knee_range_rad: tuple[float, float] = (-0.05, 1.8)
    joint_damping_nms: float = 0.002
    joint_friction_nm: float = 0.004
    # As stiff as the step allows: MuJoCo raises the time constant to two physics steps
    # (its refsafe rule), 4 ms at the 2 ms step.
    stop_solref: tuple[float, float] = (0.002, 1.0)
    stop_solimp: tuple[float, float, float] = (0.95, 0.99, 0.001)
    # Tendon routing: wrap cylinder radii (the minimal moment arms), attachment offsets.
    hip_wrap_radius_m: float = 0.012
    knee_wrap_radius_m: float = 0.010
    attach_offset_m: float = 0.011
    m1_attach_depth_m: float = 0.035
    shank_attach_depth_m: float = 0.03
    via_depth_m: float = 0.04  # cable guide on the thigh of the two-joint tendons
    tendon_spacing_m: float = 0.007
    # Nylon cable: stretch from the limit's solref (time constant, damping ratio), Coulomb
    # friction where it rubs over the wraps (N).
    cable_solref: tuple[float, float] = (0.02, 0.7)
    cable_friction_n: float = 0.15
    # Motor + spool (Faulhaber 2342 S 024 CR class, direct drive on a 5 mm spool).
    spool_height_m: float = 0.11
    eyelet_height_m: float = 0.03  # cable guide on the chassis above each hip wrap
    spool_radius_m: float = 0.005
    rotor_inertia_kgm2: float = 5.7e-7
    spool_inertia_kgm2: float = 0.3e-7
    motor_viscous_nms: float = 1.5e-6  # N m s/rad at the shaft
    motor_friction_nm: float = 0.6e-3  # N m at the shaft
    amplifier_a_per_v: float = 0.2
    torque_constant_nm_per_a: float = 0.026
    voltage_range_v: tuple[float, float] = (-10.0, 10.0)
    motor_lag_s: float = 0.006
    cable_slack_max_m: float = 0.012  # how far a spool may pay out beyond the longest path
    spool_margin_m: float = 0.012  # reel-in travel beyond the shortest path (covers stretch)
    # 2 ms: five steps per 10 ms control tick. Away from the hard stops the joint paths match
    # those of a 1 ms step within 0.01 deg RMS (tests/test_sim_fast_model.py).
    physics_dt_s: float = 0.002

    @property
    def newton_per_volt(self) -> float:
        """Cable force per amplifier volt at full motor strength (N/V)."""
        return self.amplifier_a_per_v * self.torque_constant_nm_per_a / self.spool_radius_m


def leg_inward_sign(leg: str) -> float:
    """+1 if the body's middle lies towards +x from this leg's hip (hind legs), -1 for fore."""
    return -1.0 if leg.startswith("f") else 1.0


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _leg_xml(leg: str, dim: QuadDimensions, cable: dict[str, tuple[float, float, float]]) -> tuple[str, str, str, str]:
    """Bodies (under the chassis), tendons and actuators/sensors of one leg."""
    inward = leg_inward_sign(leg)
    outward = -inward
    side = 1.0 if leg.endswith("l") else -1.0
    hx = -inward * dim.hip_x_m  # fore legs at +x, hind at -x
    hy = side * dim.hip_y_m
    lt, ls = dim.thigh_length_m, dim.shank_length_m
    rh, rk, a = dim.hip_wrap_radius_m, dim.knee_wrap_radius_m, dim.attach_offset_m
    # Lateral offsets of the three cables of the leg (keeps them apart in pictures only).
    dy = {m: side * (i - 1) * dim.tendon_spacing_m for i, m in enumerate(TENDONS_PER_LEG)}
    half_w = 1.5 * dim.tendon_spacing_m + 0.004
    # Which side of the hip each cable passes: m0, m2 outward (hip extensors), m1 inward.
    hip_side = {"m0": outward, "m1": inward, "m2": outward}
    knee_side = {"m0": outward, "m2": inward}

    hip_axis = _fmt(0, -inward, 0)  # positive rotation swings the thigh inward
    knee_axis = _fmt(0, inward, 0)  # positive rotation swings the shank outward
    j_hip, j_knee = (f"{leg}_{j}" for j in JOINTS_PER_LEG)
    color = "0.85 0.55 0.2 1" if leg.startswith("f") else "0.2 0.55 0.85 1"

    spools = []
    for m in TENDONS_PER_LEG:
        lo, hi, _ = cable[f"{leg}_{m}"]
        sx = hx + hip_side[m] * rh
        spools.append(f"""
      <body name="{leg}_{m}_spool" pos="{_fmt(sx, hy + dy[m], dim.spool_height_m)}" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="{leg}_{m}_spool" type="slide" axis="0 0 1" range="{_fmt(lo, hi)}"
               armature="{(dim.rotor_inertia_kgm2 + dim.spool_inertia_kgm2) / dim.spool_radius_m ** 2:.6g}"
               damping="{dim.motor_viscous_nms / dim.spool_radius_m ** 2:.6g}"
               frictionloss="{dim.motor_friction_nm / dim.spool_radius_m:.6g}"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="{leg}_{m}_spool" size="0.002"/>
      </body>
      <site name="{leg}_{m}_eyelet" pos="{_fmt(sx, hy + dy[m], dim.eyelet_height_m)}" size="0.0015"/>""")
    bodies = "".join(spools) + f"""
      <geom class="wrap" name="{leg}_hip_wrap" size="{rh}" fromto="{_fmt(hx, hy - half_w, 0, hx, hy + half_w, 0)}"/>
      <site name="{leg}_hip_out" pos="{_fmt(hx + outward * 2 * rh, hy, 0)}" size="0.001"/>
      <site name="{leg}_hip_in" pos="{_fmt(hx + inward * 2 * rh, hy, 0)}" size="0.001"/>
      <body name="{leg}_thigh" pos="{_fmt(hx, hy, 0)}">
        <inertial pos="{_fmt(0, 0, -0.45 * lt)}" mass="{dim.thigh_mass_kg}"
                  diaginertia="{_fmt(dim.thigh_mass_kg * lt ** 2 / 12, dim.thigh_mass_kg * lt ** 2 / 12, 2e-6)}"/>
        <joint name="{j_hip}" axis="{hip_axis}" range="{_fmt(*dim.hip_range_rad)}"/>
        <geom class="segment" fromto="{_fmt(0, 0, 0, 0, 0, -lt)}" rgba="{color}"/>
        <site name="{leg}_m1_attach" pos="{_fmt(inward * a, dy['m1'], -dim.m1_attach_depth_m)}"/>
        <site name="{leg}_m0_via" pos="{_fmt(outward * a, dy['m0'], -dim.via_depth_m)}"/>
        <site name="{leg}_m2_via" pos="{_fmt(outward * a, dy['m2'], -dim.via_depth_m)}"/>
        <geom class="wrap" name="{leg}_knee_wrap" size="{rk}" fromto="{_fmt(0, -half_w, -lt, 0, half_w, -lt)}"/>
        <site name="{leg}_knee_out" pos="{_fmt(outward * 2 * rk, 0, -lt)}" size="0.001"/>
        <site name="{leg}_knee_in" pos="{_fmt(inward * 2 * rk, 0, -lt)}" size="0.001"/>
        <body name="{leg}_shank" pos="{_fmt(0, 0, -lt)}">
          <inertial pos="{_fmt(0, 0, -0.55 * ls)}" mass="{dim.shank_mass_kg}"
                    diaginertia="{_fmt(dim.shank_mass_kg * ls ** 2 / 12, dim.shank_mass_kg * ls ** 2 / 12, 1e-6)}"/>
          <joint name="{j_knee}" axis="{knee_axis}" range="{_fmt(*dim.knee_range_rad)}"/>
          <geom class="segment" fromto="{_fmt(0, 0, 0, 0, 0, -ls)}" rgba="{color}"/>
          <geom class="foot" pos="{_fmt(0, 0, -ls)}"/>
          <site name="{leg}_m0_attach" pos="{_fmt(outward * a, dy['m0'], -dim.shank_attach_depth_m)}"/>
          <site name="{leg}_m2_attach" pos="{_fmt(inward * a, dy['m2'], -dim.shank_attach_depth_m)}"/>
        </body>
      </body>"""

    tendons = []
    for m in TENDONS_PER_LEG:
        _, _, length = cable[f"{leg}_{m}"]
        hip_site = f"{leg}_hip_out" if hip_side[m] == outward else f"{leg}_hip_in"
        path = [f'<site site="{leg}_{m}_spool"/>', f'<site site="{leg}_{m}_eyelet"/>',
                f'<geom geom="{leg}_hip_wrap" sidesite="{hip_site}"/>']
        if m in knee_side:
            path.append(f'<site site="{leg}_{m}_via"/>')
            knee_site = f"{leg}_knee_out" if knee_side[m] == outward else f"{leg}_knee_in"
            path.append(f'<geom geom="{leg}_knee_wrap" sidesite="{knee_site}"/>')
        path.append(f'<site site="{leg}_{m}_attach"/>')
        body = "\n        ".join(path)
        tendons.append(f"""
    <spatial name="{leg}_{m}" range="0 {length:.6g}" rgba="0.75 0.1 0.1 1">
        {body}
    </spatial>""")

    lo_v, hi_v = dim.voltage_range_v
    actuators = "".join(
        f"""
    <general name="{leg}_{m}" joint="{leg}_{m}_spool" ctrlrange="{_fmt(lo_v, hi_v)}" dyntype="filterexact"
             dynprm="{dim.motor_lag_s}" gaintype="fixed" gainprm="{dim.newton_per_volt:.6g}" biastype="none"/>"""
        for m in TENDONS_PER_LEG
    )
    sensors = "".join(f'\n    <tendonlimitfrc name="{leg}_{m}_tension" tendon="{leg}_{m}"/>' for m in TENDONS_PER_LEG)
    return bodies, "".join(tendons), actuators, sensors


def _document(dim: QuadDimensions, cable: dict[str, tuple[float, float, float]]) -> str:
    bodies, tendons, actuators, sensors = [], [], [], []
    for leg in LEGS:
        b, t, a, s = _leg_xml(leg, dim, cable)
        bodies.append(b)
        tendons.append(t)
        actuators.append(a)
        sensors.append(s)
    cx, cy, cz = dim.chassis_half_size_m
    return f"""<!-- Generated by quad_sim_driver/model.py (python -m quad_sim_driver.model --write).
     Edit the numbers there, not here. -->
<mujoco model="g2p_quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{dim.physics_dt_s}" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable" island="disable"/>
  </option>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>
  <default>
    <joint type="hinge" limited="true" damping="{dim.joint_damping_nms}" frictionloss="{dim.joint_friction_nm}"
           solreflimit="{_fmt(*dim.stop_solref)}" solimplimit="{_fmt(*dim.stop_solimp)}"/>
    <geom contype="0" conaffinity="0"/>
    <site size="0.0025" rgba="0.9 0.1 0.1 1"/>
    <tendon limited="true" width="0.0015" frictionloss="{dim.cable_friction_n}"
            solreflimit="{_fmt(*dim.cable_solref)}"/>
    <default class="segment">
      <geom type="capsule" size="{dim.segment_radius_m}"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.011" rgba="0.15 0.15 0.15 1"/>
    </default>
    <default class="wrap">
      <geom type="cylinder" rgba="0.7 0.7 0.7 0.6"/>
    </default>
    <default class="spool">
      <geom type="cylinder" rgba="0.3 0.3 0.3 1"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.72 0.74 0.76"
             width="256" height="256"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.95 0.96 0.98" rgb2="0.7 0.74 0.8"
             width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0.4 -0.6 1.2" dir="-0.3 0.5 -1" diffuse="0.8 0.8 0.8"/>
    <geom name="floor" type="plane" size="1 1 0.01" material="grid"/>
    <camera name="side" pos="0.0 -0.78 0.36" xyaxes="1 0 0 0 0.1 1"/>
    <camera name="three_quarter" pos="0.55 -0.55 0.55" xyaxes="0.707 0.707 0 -0.3 0.3 0.906"/>
    <body name="chassis" pos="0 0 {dim.chassis_height_m}">
      <geom name="chassis" type="box" size="{_fmt(cx, cy, cz)}" rgba="0.55 0.55 0.6 1"/>
      <geom name="stand" type="cylinder" size="0.01" fromto="0 0 {-dim.chassis_height_m} 0 0 {-cz}"
            rgba="0.4 0.4 0.4 1"/>
{"".join(bodies)}
    </body>
  </worldbody>
  <tendon>{"".join(tendons)}
  </tendon>
  <actuator>{"".join(actuators)}
  </actuator>
  <sensor>{"".join(sensors)}
  </sensor>
</mujoco>
"""


def _cable_lengths(dim: QuadDimensions) -> dict[str, tuple[float, float, float]]:
    """Spool travel (low, high) and cable length of every tendon, from its path over the joint box.

    The cable is as long as its path at the middle of the range of path lengths (spools at 0);
    the spool can pay out ``cable_slack_max_m`` beyond the longest path and reel in
    ``spool_margin_m`` beyond the shortest one.
    """
    placeholder = {f"{leg}_{m}": (-0.1, 0.1, 10.0) for leg in LEGS for m in TENDONS_PER_LEG}
    model = mujoco.MjModel.from_xml_string(_document(dim, placeholder))
    data = mujoco.MjData(model)
    hips = np.linspace(*dim.hip_range_rad, 19)
    knees = np.linspace(*dim.knee_range_rad, 19)
    lengths = []
    for h in hips:
        for k in knees:
            for leg in LEGS:
                data.joint(f"{leg}_hip").qpos[0] = h
                data.joint(f"{leg}_knee").qpos[0] = k
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_tendon(model, data)
            lengths.append(data.ten_length.copy())
    lengths = np.array(lengths)
    out = {}
    for leg in LEGS:
        for m in TENDONS_PER_LEG:
            i = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TENDON, f"{leg}_{m}")
            lmin, lmax = float(lengths[:, i].min()), float(lengths[:, i].max())
            cable = 0.5 * (lmin + lmax)
            # Reeling in s metres lengthens the spool-to-hip segment by s (slide is along it).
            out[f"{leg}_{m}"] = (cable - lmax - dim.cable_slack_max_m, cable - lmin + dim.spool_margin_m, cable)
    return out


def build_mjcf(dim: QuadDimensions | None = None) -> str:
    """The MJCF text of the quadruped.

    Args:
        dim: the dimensions; the defaults describe the robot.

    Returns:
        the model as an XML string that ``mujoco.MjModel.from_xml_string`` accepts.
    """
    dim = dim or QuadDimensions()
    if not math.isclose(dim.voltage_range_v[0], -dim.voltage_range_v[1]):
        raise ValueError("voltage_range_v must be symmetric, e.g. (-10, 10)")
    return _document(dim, _cable_lengths(dim))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"write {MODEL_PATH}")
    args = parser.parse_args(argv)
    xml = build_mjcf()
    if args.write:
        MODEL_PATH.parent.mkdir(parents=True, exist_ok=True)
        MODEL_PATH.write_text(xml)
        print(f"wrote {MODEL_PATH}")
    else:
        sys.stdout.write(xml)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
