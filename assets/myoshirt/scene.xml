<mujoco model="myoshirt scene">
  <include file="myoshirt.xml"/>
  <worldbody>
    <light pos="0 -1.5 3" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="2 2 0.01" rgba="0.85 0.85 0.85 1"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
