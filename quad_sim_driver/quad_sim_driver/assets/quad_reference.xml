<!-- The quadruped at a 1 ms physics step with MuJoCo's island discovery on: the model that
     quad.xml (2 ms step, islands off) is checked against in tests/test_sim_fast_model.py and
     bench/bench_sim.py. Same bodies, joints, tendons, actuators and sensors as quad.xml;
     never edited by hand, and not used to run the robot. -->
<mujoco model="g2p_quadruped">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <visual>
    <global offwidth="960" offheight="720"/>
    <quality shadowsize="2048"/>
  </visual>
  <default>
    <joint type="hinge" limited="true" damping="0.002" frictionloss="0.004"
           solreflimit="0.002 1" solimplimit="0.95 0.99 0.001"/>
    <geom contype="0" conaffinity="0"/>
    <site size="0.0025" rgba="0.9 0.1 0.1 1"/>
    <tendon limited="true" width="0.0015" frictionloss="0.15"
            solreflimit="0.02 0.7"/>
    <default class="segment">
      <geom type="capsule" size="0.008"/>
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
    <body name="chassis" pos="0 0 0.35">
      <geom name="chassis" type="box" size="0.12 0.05 0.02" rgba="0.55 0.55 0.6 1"/>
      <geom name="stand" type="cylinder" size="0.01" fromto="0 0 -0.35 0 0 -0.02"
            rgba="0.4 0.4 0.4 1"/>

      <body name="fl_m0_spool" pos="0.102 0.068 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fl_m0_spool" type="slide" axis="0 0 1" range="-0.0484561 0.0484561"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fl_m0_spool" size="0.002"/>
      </body>
      <site name="fl_m0_eyelet" pos="0.102 0.068 0.03" size="0.0015"/>
      <body name="fl_m1_spool" pos="0.078 0.075 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fl_m1_spool" type="slide" axis="0 0 1" range="-0.0256364 0.0256364"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fl_m1_spool" size="0.002"/>
      </body>
      <site name="fl_m1_eyelet" pos="0.078 0.075 0.03" size="0.0015"/>
      <body name="fl_m2_spool" pos="0.102 0.082 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fl_m2_spool" type="slide" axis="0 0 1" range="-0.0350867 0.0350867"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fl_m2_spool" size="0.002"/>
      </body>
      <site name="fl_m2_eyelet" pos="0.102 0.082 0.03" size="0.0015"/>
      <geom class="wrap" name="fl_hip_wrap" size="0.012" fromto="0.09 0.0605 0 0.09 0.0895 0"/>
      <site name="fl_hip_out" pos="0.114 0.075 0" size="0.001"/>
      <site name="fl_hip_in" pos="0.066 0.075 0" size="0.001"/>
      <body name="fl_thigh" pos="0.09 0.075 0">
        <inertial pos="0 0 -0.045" mass="0.035"
                  diaginertia="2.91667e-05 2.91667e-05 2e-06"/>
        <joint name="fl_hip" axis="0 1 0" range="-0.9 0.9"/>
        <geom class="segment" fromto="0 0 0 0 0 -0.1" rgba="0.85 0.55 0.2 1"/>
        <site name="fl_m1_attach" pos="-0.011 0 -0.035"/>
        <site name="fl_m0_via" pos="0.011 -0.007 -0.04"/>
        <site name="fl_m2_via" pos="0.011 0.007 -0.04"/>
        <geom class="wrap" name="fl_knee_wrap" size="0.01" fromto="0 -0.0145 -0.1 0 0.0145 -0.1"/>
        <site name="fl_knee_out" pos="0.02 0 -0.1" size="0.001"/>
        <site name="fl_knee_in" pos="-0.02 0 -0.1" size="0.001"/>
        <body name="fl_shank" pos="0 0 -0.1">
          <inertial pos="0 0 -0.0605" mass="0.024"
                    diaginertia="2.42e-05 2.42e-05 1e-06"/>
          <joint name="fl_knee" axis="0 -1 0" range="-0.05 1.8"/>
          <geom class="segment" fromto="0 0 0 0 0 -0.11" rgba="0.85 0.55 0.2 1"/>
          <geom class="foot" pos="0 0 -0.11"/>
          <site name="fl_m0_attach" pos="0.011 -0.007 -0.03"/>
          <site name="fl_m2_attach" pos="-0.011 0.007 -0.03"/>
        </body>
      </body>
      <body name="fr_m0_spool" pos="0.102 -0.068 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fr_m0_spool" type="slide" axis="0 0 1" range="-0.0484561 0.0484561"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fr_m0_spool" size="0.002"/>
      </body>
      <site name="fr_m0_eyelet" pos="0.102 -0.068 0.03" size="0.0015"/>
      <body name="fr_m1_spool" pos="0.078 -0.075 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fr_m1_spool" type="slide" axis="0 0 1" range="-0.0256364 0.0256364"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fr_m1_spool" size="0.002"/>
      </body>
      <site name="fr_m1_eyelet" pos="0.078 -0.075 0.03" size="0.0015"/>
      <body name="fr_m2_spool" pos="0.102 -0.082 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="fr_m2_spool" type="slide" axis="0 0 1" range="-0.0350867 0.0350867"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="fr_m2_spool" size="0.002"/>
      </body>
      <site name="fr_m2_eyelet" pos="0.102 -0.082 0.03" size="0.0015"/>
      <geom class="wrap" name="fr_hip_wrap" size="0.012" fromto="0.09 -0.0895 0 0.09 -0.0605 0"/>
      <site name="fr_hip_out" pos="0.114 -0.075 0" size="0.001"/>
      <site name="fr_hip_in" pos="0.066 -0.075 0" size="0.001"/>
      <body name="fr_thigh" pos="0.09 -0.075 0">
        <inertial pos="0 0 -0.045" mass="0.035"
                  diaginertia="2.91667e-05 2.91667e-05 2e-06"/>
        <joint name="fr_hip" axis="0 1 0" range="-0.9 0.9"/>
        <geom class="segment" fromto="0 0 0 0 0 -0.1" rgba="0.85 0.55 0.2 1"/>
        <site name="fr_m1_attach" pos="-0.011 -0 -0.035"/>
        <site name="fr_m0_via" pos="0.011 0.007 -0.04"/>
        <site name="fr_m2_via" pos="0.011 -0.007 -0.04"/>
        <geom class="wrap" name="fr_knee_wrap" size="0.01" fromto="0 -0.0145 -0.1 0 0.0145 -0.1"/>
        <site name="fr_knee_out" pos="0.02 0 -0.1" size="0.001"/>
        <site name="fr_knee_in" pos="-0.02 0 -0.1" size="0.001"/>
        <body name="fr_shank" pos="0 0 -0.1">
          <inertial pos="0 0 -0.0605" mass="0.024"
                    diaginertia="2.42e-05 2.42e-05 1e-06"/>
          <joint name="fr_knee" axis="0 -1 0" range="-0.05 1.8"/>
          <geom class="segment" fromto="0 0 0 0 0 -0.11" rgba="0.85 0.55 0.2 1"/>
          <geom class="foot" pos="0 0 -0.11"/>
          <site name="fr_m0_attach" pos="0.011 0.007 -0.03"/>
          <site name="fr_m2_attach" pos="-0.011 -0.007 -0.03"/>
        </body>
      </body>
      <body name="hl_m0_spool" pos="-0.102 0.068 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hl_m0_spool" type="slide" axis="0 0 1" range="-0.0484561 0.0484561"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hl_m0_spool" size="0.002"/>
      </body>
      <site name="hl_m0_eyelet" pos="-0.102 0.068 0.03" size="0.0015"/>
      <body name="hl_m1_spool" pos="-0.078 0.075 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hl_m1_spool" type="slide" axis="0 0 1" range="-0.0256364 0.0256364"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hl_m1_spool" size="0.002"/>
      </body>
      <site name="hl_m1_eyelet" pos="-0.078 0.075 0.03" size="0.0015"/>
      <body name="hl_m2_spool" pos="-0.102 0.082 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hl_m2_spool" type="slide" axis="0 0 1" range="-0.0350867 0.0350867"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hl_m2_spool" size="0.002"/>
      </body>
      <site name="hl_m2_eyelet" pos="-0.102 0.082 0.03" size="0.0015"/>
      <geom class="wrap" name="hl_hip_wrap" size="0.012" fromto="-0.09 0.0605 0 -0.09 0.0895 0"/>
      <site name="hl_hip_out" pos="-0.114 0.075 0" size="0.001"/>
      <site name="hl_hip_in" pos="-0.066 0.075 0" size="0.001"/>
      <body name="hl_thigh" pos="-0.09 0.075 0">
        <inertial pos="0 0 -0.045" mass="0.035"
                  diaginertia="2.91667e-05 2.91667e-05 2e-06"/>
        <joint name="hl_hip" axis="0 -1 0" range="-0.9 0.9"/>
        <geom class="segment" fromto="0 0 0 0 0 -0.1" rgba="0.2 0.55 0.85 1"/>
        <site name="hl_m1_attach" pos="0.011 0 -0.035"/>
        <site name="hl_m0_via" pos="-0.011 -0.007 -0.04"/>
        <site name="hl_m2_via" pos="-0.011 0.007 -0.04"/>
        <geom class="wrap" name="hl_knee_wrap" size="0.01" fromto="0 -0.0145 -0.1 0 0.0145 -0.1"/>
        <site name="hl_knee_out" pos="-0.02 0 -0.1" size="0.001"/>
        <site name="hl_knee_in" pos="0.02 0 -0.1" size="0.001"/>
        <body name="hl_shank" pos="0 0 -0.1">
          <inertial pos="0 0 -0.0605" mass="0.024"
                    diaginertia="2.42e-05 2.42e-05 1e-06"/>
          <joint name="hl_knee" axis="0 1 0" range="-0.05 1.8"/>
          <geom class="segment" fromto="0 0 0 0 0 -0.11" rgba="0.2 0.55 0.85 1"/>
          <geom class="foot" pos="0 0 -0.11"/>
          <site name="hl_m0_attach" pos="-0.011 -0.007 -0.03"/>
          <site name="hl_m2_attach" pos="0.011 0.007 -0.03"/>
        </body>
      </body>
      <body name="hr_m0_spool" pos="-0.102 -0.068 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hr_m0_spool" type="slide" axis="0 0 1" range="-0.0484561 0.0484561"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hr_m0_spool" size="0.002"/>
      </body>
      <site name="hr_m0_eyelet" pos="-0.102 -0.068 0.03" size="0.0015"/>
      <body name="hr_m1_spool" pos="-0.078 -0.075 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hr_m1_spool" type="slide" axis="0 0 1" range="-0.0256364 0.0256364"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hr_m1_spool" size="0.002"/>
      </body>
      <site name="hr_m1_eyelet" pos="-0.078 -0.075 0.03" size="0.0015"/>
      <body name="hr_m2_spool" pos="-0.102 -0.082 0.11" gravcomp="1">
        <inertial pos="0 0 0" mass="0.002" diaginertia="1e-7 1e-7 1e-7"/>
        <joint name="hr_m2_spool" type="slide" axis="0 0 1" range="-0.0350867 0.0350867"
               armature="0.024"
               damping="0.06"
               frictionloss="0.12"/>
        <geom class="spool" size="0.006 0.004" fromto="0 -0.004 0 0 0.004 0"/>
        <site name="hr_m2_spool" size="0.002"/>
      </body>
      <site name="hr_m2_eyelet" pos="-0.102 -0.082 0.03" size="0.0015"/>
      <geom class="wrap" name="hr_hip_wrap" size="0.012" fromto="-0.09 -0.0895 0 -0.09 -0.0605 0"/>
      <site name="hr_hip_out" pos="-0.114 -0.075 0" size="0.001"/>
      <site name="hr_hip_in" pos="-0.066 -0.075 0" size="0.001"/>
      <body name="hr_thigh" pos="-0.09 -0.075 0">
        <inertial pos="0 0 -0.045" mass="0.035"
                  diaginertia="2.91667e-05 2.91667e-05 2e-06"/>
        <joint name="hr_hip" axis="0 -1 0" range="-0.9 0.9"/>
        <geom class="segment" fromto="0 0 0 0 0 -0.1" rgba="0.2 0.55 0.85 1"/>
        <site name="hr_m1_attach" pos="0.011 -0 -0.035"/>
        <site name="hr_m0_via" pos="-0.011 0.007 -0.04"/>
        <site name="hr_m2_via" pos="-0.011 -0.007 -0.04"/>
        <geom class="wrap" name="hr_knee_wrap" size="0.01" fromto="0 -0.0145 -0.1 0 0.0145 -0.1"/>
        <site name="hr_knee_out" pos="-0.02 0 -0.1" size="0.001"/>
        <site name="hr_knee_in" pos="0.02 0 -0.1" size="0.001"/>
        <body name="hr_shank" pos="0 0 -0.1">
          <inertial pos="0 0 -0.0605" mass="0.024"
                    diaginertia="2.42e-05 2.42e-05 1e-06"/>
          <joint name="hr_knee" axis="0 1 0" range="-0.05 1.8"/>
          <geom class="segment" fromto="0 0 0 0 0 -0.11" rgba="0.2 0.55 0.85 1"/>
          <geom class="foot" pos="0 0 -0.11"/>
          <site name="hr_m0_attach" pos="-0.011 0.007 -0.03"/>
          <site name="hr_m2_attach" pos="0.011 -0.007 -0.03"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="fl_m0" range="0 0.214881" rgba="0.75 0.1 0.1 1">
        <site site="fl_m0_spool"/>
        <site site="fl_m0_eyelet"/>
        <geom geom="fl_hip_wrap" sidesite="fl_hip_out"/>
        <site site="fl_m0_via"/>
        <geom geom="fl_knee_wrap" sidesite="fl_knee_out"/>
        <site site="fl_m0_attach"/>
    </spatial>
    <spatial name="fl_m1" range="0 0.142178" rgba="0.75 0.1 0.1 1">
        <site site="fl_m1_spool"/>
        <site site="fl_m1_eyelet"/>
        <geom geom="fl_hip_wrap" sidesite="fl_hip_in"/>
        <site site="fl_m1_attach"/>
    </spatial>
    <spatial name="fl_m2" range="0 0.249377" rgba="0.75 0.1 0.1 1">
        <site site="fl_m2_spool"/>
        <site site="fl_m2_eyelet"/>
        <geom geom="fl_hip_wrap" sidesite="fl_hip_out"/>
        <site site="fl_m2_via"/>
        <geom geom="fl_knee_wrap" sidesite="fl_knee_in"/>
        <site site="fl_m2_attach"/>
    </spatial>
    <spatial name="fr_m0" range="0 0.214881" rgba="0.75 0.1 0.1 1">
        <site site="fr_m0_spool"/>
        <site site="fr_m0_eyelet"/>
        <geom geom="fr_hip_wrap" sidesite="fr_hip_out"/>
        <site site="fr_m0_via"/>
        <geom geom="fr_knee_wrap" sidesite="fr_knee_out"/>
        <site site="fr_m0_attach"/>
    </spatial>
    <spatial name="fr_m1" range="0 0.142178" rgba="0.75 0.1 0.1 1">
        <site site="fr_m1_spool"/>
        <site site="fr_m1_eyelet"/>
        <geom geom="fr_hip_wrap" sidesite="fr_hip_in"/>
        <site site="fr_m1_attach"/>
    </spatial>
    <spatial name="fr_m2" range="0 0.249377" rgba="0.75 0.1 0.1 1">
        <site site="fr_m2_spool"/>
        <site site="fr_m2_eyelet"/>
        <geom geom="fr_hip_wrap" sidesite="fr_hip_out"/>
        <site site="fr_m2_via"/>
        <geom geom="fr_knee_wrap" sidesite="fr_knee_in"/>
        <site site="fr_m2_attach"/>
    </spatial>
    <spatial name="hl_m0" range="0 0.214881" rgba="0.75 0.1 0.1 1">
        <site site="hl_m0_spool"/>
        <site site="hl_m0_eyelet"/>
        <geom geom="hl_hip_wrap" sidesite="hl_hip_out"/>
        <site site="hl_m0_via"/>
        <geom geom="hl_knee_wrap" sidesite="hl_knee_out"/>
        <site site="hl_m0_attach"/>
    </spatial>
    <spatial name="hl_m1" range="0 0.142178" rgba="0.75 0.1 0.1 1">
        <site site="hl_m1_spool"/>
        <site site="hl_m1_eyelet"/>
        <geom geom="hl_hip_wrap" sidesite="hl_hip_in"/>
        <site site="hl_m1_attach"/>
    </spatial>
    <spatial name="hl_m2" range="0 0.249377" rgba="0.75 0.1 0.1 1">
        <site site="hl_m2_spool"/>
        <site site="hl_m2_eyelet"/>
        <geom geom="hl_hip_wrap" sidesite="hl_hip_out"/>
        <site site="hl_m2_via"/>
        <geom geom="hl_knee_wrap" sidesite="hl_knee_in"/>
        <site site="hl_m2_attach"/>
    </spatial>
    <spatial name="hr_m0" range="0 0.214881" rgba="0.75 0.1 0.1 1">
        <site site="hr_m0_spool"/>
        <site site="hr_m0_eyelet"/>
        <geom geom="hr_hip_wrap" sidesite="hr_hip_out"/>
        <site site="hr_m0_via"/>
        <geom geom="hr_knee_wrap" sidesite="hr_knee_out"/>
        <site site="hr_m0_attach"/>
    </spatial>
    <spatial name="hr_m1" range="0 0.142178" rgba="0.75 0.1 0.1 1">
        <site site="hr_m1_spool"/>
        <site site="hr_m1_eyelet"/>
        <geom geom="hr_hip_wrap" sidesite="hr_hip_in"/>
        <site site="hr_m1_attach"/>
    </spatial>
    <spatial name="hr_m2" range="0 0.249377" rgba="0.75 0.1 0.1 1">
        <site site="hr_m2_spool"/>
        <site site="hr_m2_eyelet"/>
        <geom geom="hr_hip_wrap" sidesite="hr_hip_out"/>
        <site site="hr_m2_via"/>
        <geom geom="hr_knee_wrap" sidesite="hr_knee_in"/>
        <site site="hr_m2_attach"/>
    </spatial>
  </tendon>
  <actuator>
    <general name="fl_m0" joint="fl_m0_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="fl_m1" joint="fl_m1_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="fl_m2" joint="fl_m2_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="fr_m0" joint="fr_m0_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="fr_m1" joint="fr_m1_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="fr_m2" joint="fr_m2_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hl_m0" joint="hl_m0_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hl_m1" joint="hl_m1_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hl_m2" joint="hl_m2_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hr_m0" joint="hr_m0_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hr_m1" joint="hr_m1_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
    <general name="hr_m2" joint="hr_m2_spool" ctrlrange="-10 10" dyntype="filterexact"
             dynprm="0.006" gaintype="fixed" gainprm="1.04" biastype="none"/>
  </actuator>
  <sensor>
    <tendonlimitfrc name="fl_m0_tension" tendon="fl_m0"/>
    <tendonlimitfrc name="fl_m1_tension" tendon="fl_m1"/>
    <tendonlimitfrc name="fl_m2_tension" tendon="fl_m2"/>
    <tendonlimitfrc name="fr_m0_tension" tendon="fr_m0"/>
    <tendonlimitfrc name="fr_m1_tension" tendon="fr_m1"/>
    <tendonlimitfrc name="fr_m2_tension" tendon="fr_m2"/>
    <tendonlimitfrc name="hl_m0_tension" tendon="hl_m0"/>
    <tendonlimitfrc name="hl_m1_tension" tendon="hl_m1"/>
    <tendonlimitfrc name="hl_m2_tension" tendon="hl_m2"/>
    <tendonlimitfrc name="hr_m0_tension" tendon="hr_m0"/>
    <tendonlimitfrc name="hr_m1_tension" tendon="hr_m1"/>
    <tendonlimitfrc name="hr_m2_tension" tendon="hr_m2"/>
  </sensor>
</mujoco>
