<mujoco model="cable4">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"/>
  <default>
    <joint type="hinge" axis="0 0 1" limited="true" damping="0.1" armature="0.005"/>
    <tendon width="0.0025" rgba="0.95 0.85 0.2 1"/>
  </default>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="2 2 0.05" rgba="0.85 0.85 0.85 1" contype="0" conaffinity="0"/>
    <geom name="torso" type="box" pos="0 0 1.16" size="0.10 0.15 0.28" rgba="0.7 0.7 0.75 0.5" contype="0" conaffinity="0"/>
    <geom name="head" type="sphere" pos="0 0 1.6199999999999999" size="0.1" rgba="0.7 0.7 0.75 0.5" contype="0" conaffinity="0"/>
    <body name="base" pos="0.0 -0.19 1.42" quat="0.5 0.5 0.5 -0.5">
      <geom name="shoulder_cuff_hub" type="sphere" pos="-0.12 0 0" size="0.025" rgba="0.6 0.6 0.65 0.8" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 0 0 -0.22498 0.2671 0.02337" size="0.008" rgba="0.6 0.6 0.65 0.6" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 0 0 0.0305 -0.22412 0.2671" size="0.008" rgba="0.6 0.6 0.65 0.6" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 0 0 0.11971 -0.3239 0.05711" size="0.008" rgba="0.6 0.6 0.65 0.6" contype="0" conaffinity="0"/>
      <geom type="capsule" fromto="-0.12 0 0 -0.22498 0.0917 -0.25195" size="0.008" rgba="0.6 0.6 0.65 0.6" contype="0" conaffinity="0"/>
      <site name="exit_shoulder_1" pos="-0.22498 0.2671 0.02337" size="0.008" rgba="0.9 0.5 0.1 1"/>
      <site name="exit_shoulder_2" pos="0.0305 -0.22412 0.2671" size="0.008" rgba="0.9 0.5 0.1 1"/>
      <site name="exit_shoulder_3" pos="0.11971 -0.3239 0.05711" size="0.008" rgba="0.9 0.5 0.1 1"/>
      <site name="exit_shoulder_4" pos="-0.22498 0.0917 -0.25195" size="0.008" rgba="0.9 0.5 0.1 1"/>
      <body name="upper_arm">
        <joint name="q1_shoulder_flexion" axis="0 0 1" range="-50.0 50.0"/>
        <joint name="q2_shoulder_adduction" axis="0 1 0" range="-45.0 45.0"/>
        <joint name="q3_shoulder_rotation" axis="0 0 1" range="0.0 45.0"/>
        <inertial pos="0.16259723999999998 0.0 0.0" mass="1.9783" diaginertia="0.003919042912135068 0.011359792668042204 0.012751332340096573"/>
        <geom name="upper_arm" type="capsule" fromto="0.03 0 0 0.25170000000000003 0 0" size="0.045" rgba="0.8 0.7 0.6 1" contype="0" conaffinity="0"/>
        <geom name="upper_arm_cuff" type="cylinder" fromto="0.24352999999999997 0 0 0.26353 0 0" size="0.09999817759579438" rgba="0.6 0.6 0.65 0.35" contype="0" conaffinity="0"/>
        <geom type="capsule" fromto="0.1817 0 0 0.1817 0.0 -0.07" size="0.006" rgba="0.6 0.6 0.65 0.8" contype="0" conaffinity="0"/>
        <geom type="capsule" fromto="0.2817 0 0 0.2817 0.0 0.08" size="0.006" rgba="0.6 0.6 0.65 0.8" contype="0" conaffinity="0"/>
        <site name="upper_arm_cuff" pos="0.25353 0 0" size="0.01"/>
        <site name="exit_elbow_flexor" pos="0.1817 0.0 -0.07" size="0.008" rgba="0.9 0.5 0.1 1"/>
        <site name="exit_elbow_extensor" pos="0.2817 0.0 0.08" size="0.008" rgba="0.9 0.5 0.1 1"/>
        <site name="anchor_shoulder_1" pos="0.25353 0.0766 0.06428" size="0.007" rgba="0.1 0.5 0.9 1"/>
        <site name="anchor_shoulder_2" pos="0.25353 0.0766 0.06428" size="0.007" rgba="0.1 0.5 0.9 1"/>
        <site name="anchor_shoulder_3" pos="0.25353 -0.02588 -0.09659" size="0.007" rgba="0.1 0.5 0.9 1"/>
        <site name="anchor_shoulder_4" pos="0.25353 -0.00872 -0.09962" size="0.007" rgba="0.1 0.5 0.9 1"/>
        <body name="forearm" pos="0.2817 0 0" quat="0.7071067811865476 -0.7071067811865475 0.0 0.0">
          <joint name="q4_elbow_flexion" axis="0 0 1" range="0.0 70.0"/>
          <inertial pos="0.12299486 0.0 0.0" mass="1.1826" diaginertia="0.0012519593263399856 0.0065138483466480965 0.0060049753221928515"/>
          <geom name="forearm" type="capsule" fromto="0.03 0 0 0.2689 0 0" size="0.035" rgba="0.8 0.7 0.6 1" contype="0" conaffinity="0"/>
          <geom name="forearm_cuff" type="cylinder" fromto="0.09000000000000001 0 0 0.11 0 0" size="0.07" rgba="0.6 0.6 0.65 0.35" contype="0" conaffinity="0"/>
          <site name="forearm_cuff" pos="0.1 0 0" size="0.01"/>
          <site name="anchor_elbow_flexor" pos="0.1 0.07 0.0" size="0.007" rgba="0.1 0.5 0.9 1"/>
          <site name="anchor_elbow_extensor" pos="0.04 -0.08 0.0" size="0.007" rgba="0.1 0.5 0.9 1"/>
          <body name="hand" pos="0.33699799999999996 0 0">
            <inertial pos="0.0 0.0 0.0" mass="0.4453" diaginertia="0.0005320543178405319 0.0013049278927818877 0.000870766990079508"/>
            <geom name="hand" type="box" size="0.045 0.012 0.04" rgba="0.8 0.7 0.6 1" contype="0" conaffinity="0"/>
            <site name="grip" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <spatial name="cable_shoulder_1"><site site="exit_shoulder_1"/><site site="anchor_shoulder_1"/></spatial>
    <spatial name="cable_shoulder_2"><site site="exit_shoulder_2"/><site site="anchor_shoulder_2"/></spatial>
    <spatial name="cable_shoulder_3"><site site="exit_shoulder_3"/><site site="anchor_shoulder_3"/></spatial>
    <spatial name="cable_shoulder_4"><site site="exit_shoulder_4"/><site site="anchor_shoulder_4"/></spatial>
    <spatial name="cable_elbow_flexor"><site site="exit_elbow_flexor"/><site site="anchor_elbow_flexor"/></spatial>
    <spatial name="cable_elbow_extensor"><site site="exit_elbow_extensor"/><site site="anchor_elbow_extensor"/></spatial>
  </tendon>
  <actuator>
    <motor name="drive_shoulder_1" tendon="cable_shoulder_1" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
    <motor name="drive_shoulder_2" tendon="cable_shoulder_2" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
    <motor name="drive_shoulder_3" tendon="cable_shoulder_3" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
    <motor name="drive_shoulder_4" tendon="cable_shoulder_4" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
    <motor name="drive_elbow_flexor" tendon="cable_elbow_flexor" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
    <motor name="drive_elbow_extensor" tendon="cable_elbow_extensor" gear="-1" ctrllimited="true" ctrlrange="0 60.0"/>
  </actuator>
  <sensor>
    <tendonpos name="length_shoulder_1" tendon="cable_shoulder_1"/>
    <tendonpos name="length_shoulder_2" tendon="cable_shoulder_2"/>
    <tendonpos name="length_shoulder_3" tendon="cable_shoulder_3"/>
    <tendonpos name="length_shoulder_4" tendon="cable_shoulder_4"/>
    <tendonpos name="length_elbow_flexor" tendon="cable_elbow_flexor"/>
    <tendonpos name="length_elbow_extensor" tendon="cable_elbow_extensor"/>
    <tendonvel name="speed_shoulder_1" tendon="cable_shoulder_1"/>
    <tendonvel name="speed_shoulder_2" tendon="cable_shoulder_2"/>
    <tendonvel name="speed_shoulder_3" tendon="cable_shoulder_3"/>
    <tendonvel name="speed_shoulder_4" tendon="cable_shoulder_4"/>
    <tendonvel name="speed_elbow_flexor" tendon="cable_elbow_flexor"/>
    <tendonvel name="speed_elbow_extensor" tendon="cable_elbow_extensor"/>
    <jointpos name="angle_q1_shoulder_flexion" joint="q1_shoulder_flexion"/>
    <jointpos name="angle_q2_shoulder_adduction" joint="q2_shoulder_adduction"/>
    <jointpos name="angle_q3_shoulder_rotation" joint="q3_shoulder_rotation"/>
    <jointpos name="angle_q4_elbow_flexion" joint="q4_elbow_flexion"/>
  </sensor>
</mujoco>
