<mujoco model="myoshirt">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="800" offheight="600"/></visual>
  <default><site rgba="0.9 0.2 0.2 1" size="0.008"/></default>
  <worldbody>
    <body name="thorax" pos="0 0 0">
      <geom name="torso" type="box" pos="0 0 1.150" size="0.16 0.10 0.26"
            rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="pelvis" type="box" pos="0 0 0.780" size="0.15 0.09 0.12"
            rgba="0.55 0.65 0.8 0.6" contype="0" conaffinity="0"/>
      <geom name="neck" type="capsule" fromto="0 0 1.400 0 0 1.560" size="0.045"
            rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0"/>
      <geom name="head" type="sphere" pos="0 0 1.650" size="0.1" rgba="0.9 0.8 0.7 1"
            contype="0" conaffinity="0"/>
      <site name="anchor_acromion" pos="0.19997 -0.04500 1.47453"/>
      <body name="upper_arm" pos="0.18 0.0 1.4">
        <joint name="shoulder_elevation" type="hinge" axis="0 -1 0" range="-10.0 175.0"
               damping="0.3"/>
        <inertial pos="0 0 -0.16344" mass="2.03250" diaginertia="0.011792 0.0132365 0.00406815"/>
        <geom name="upper_arm_geom" type="capsule" fromto="0 0 0 0 0 -0.28316" size="0.0450" rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0" mass="0"/>
        <geom name="cuff" type="cylinder" pos="0 0 -0.2332" size="0.052 0.03" rgba="0.2 0.3 0.5 1"
              contype="0" conaffinity="0" mass="0"/>
        <site name="anchor_upper_arm" pos="0 -0.0450 -0.23316"/>
        <body name="forearm" pos="0 0 -0.28316">
          <inertial pos="0 0 -0.12363" mass="1.21500" diaginertia="0.00623345 0.00676168 0.00129959"/>
          <geom name="forearm_geom" type="capsule" fromto="0 0 0 0 0 -0.27029" size="0.0350" rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0" mass="0"/>
          <body name="hand" pos="0 0 -0.27029">
            <inertial pos="0 0 -0.06845" mass="0.45750" diaginertia="0.000903897 0.00135458 0.000552297"/>
            <geom name="hand_geom" type="capsule" fromto="0 0 0 0 0 -0.08665" size="0.0300" rgba="0.9 0.8 0.7 1" contype="0" conaffinity="0" mass="0"/>
          </body>
        </body>
      </body>
    </body>
    <body name="spool_carriage" pos="0.17997 -0.14500 1.22453">
      <joint name="spool" type="slide" axis="-0.074074 -0.370370 -0.925926"
             armature="14.73200" damping="62.0000"
             frictionloss="20.0" range="-0.5 1.5"
             actuatorfrclimited="true" actuatorfrcrange="-259.038 259.038"/>
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <geom type="cylinder" size="0.025 0.01" euler="90 0 0" rgba="0.2 0.2 0.25 1"
            contype="0" conaffinity="0" mass="0"/>
      <site name="spool_exit" pos="0 0 0" size="0.006"/>
    </body>
  </worldbody>
  <tendon>
    <spatial name="tendon" stiffness="3950.00"
             springlength="0 0.578334" width="0.002" rgba="0.95 0.55 0.1 1">
      <site site="anchor_upper_arm"/>
      <site site="anchor_acromion"/>
      <site site="spool_exit"/>
    </spatial>
  </tendon>
  <custom>
    <numeric name="tendon_damping" data="62.8662"/>
  </custom>
  <actuator>
    <general name="drive_current" joint="spool" group="1"
             dyntype="filterexact" dynprm="0.0003" actearly="true" gainprm="1"
             forcelimited="true" forcerange="-259.038 259.038"
             ctrllimited="true" ctrlrange="-259.038 259.038"/>
    <general name="drive_speed" joint="spool" group="2"
             gear="66.666667" gainprm="0.833075" biastype="affine" biasprm="0 0 -0.833075"
             ctrllimited="true" ctrlrange="-32.0 32.0"/>
    <general name="drive_speed_integral" joint="spool" group="2"
             gear="66.666667" dyntype="integrator" actearly="true" gainprm="52.343644"
             biastype="affine" biasprm="0 -52.343644 0" ctrllimited="true" ctrlrange="-32.0 32.0"/>
    <motor name="human_shoulder" joint="shoulder_elevation" gear="1"
           ctrllimited="true" ctrlrange="-80 80"/>
  </actuator>
</mujoco>
