<mujoco model="myoshirt_testbench">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="800" offheight="600"/></visual>
  <default><site rgba="0.9 0.2 0.2 1" size="0.008"/></default>
  <worldbody>
    <light pos="0 -1.5 3" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>
    <body name="frame" pos="0 0 0">
      <geom name="frame_post" type="box" pos="0.180 -0.065 1.100"
            size="0.02 0.02 0.45" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <geom name="frame_beam" type="box" pos="0.300 -0.065 1.400"
            size="0.16 0.02 0.02" rgba="0.4 0.4 0.45 1" contype="0" conaffinity="0"/>
      <site name="anchor_acromion" pos="0.19997 -0.04500 1.47453"/>
      <site name="anchor_upper_arm" pos="0.43257 -0.04500 1.40000"/>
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
    <spatial name="tendon" stiffness="18750.00"
             springlength="0 0.514251" width="0.002" rgba="0.95 0.55 0.1 1">
      <site site="anchor_upper_arm"/>
      <site site="anchor_acromion"/>
      <site site="spool_exit"/>
    </spatial>
  </tendon>
  <custom>
    <numeric name="tendon_damping" data="89.5247"/>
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
  </actuator>
</mujoco>
