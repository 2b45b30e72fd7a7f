<!-- Scene for the fesmj knee: includes the plant and adds a floor, lights and cameras.
     Rendering only; nothing here changes the dynamics. -->
<mujoco model="fesmj_knee_scene">
  <include file="knee.xml"/>

  <statistic center="0 0 0.4" extent="0.9"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.22 0.24 0.28" rgb2="0.18 0.2 0.24"
             width="300" height="300" mark="edge" markrgb="0.3 0.32 0.36"/>
    <material name="grid" texture="grid" texrepeat="4 4" texuniform="true" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.3 -1.2 1.6" dir="-0.2 0.6 -0.8" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="grid" contype="0" conaffinity="0"/>
    <!-- Ghost shank: a translucent copy of the shank at the reference angle. A mocap body
         (fixed unless moved; no joint, no mass) that fesmj's renderer turns about the knee axis
         every frame. Its pose here is the rest pose; the knee is at the thigh's origin. -->
    <body name="ghost_shank" mocap="true" pos="0 0 0.55">
      <geom name="ghost_shank" type="capsule" fromto="0 0 -0.045 0 0 -0.40" size="0.042"
            rgba="0.25 0.65 1 0.22" contype="0" conaffinity="0" group="2"/>
      <geom name="ghost_foot" type="box" pos="0.06 0 -0.43" size="0.112 0.047 0.027"
            rgba="0.25 0.65 1 0.22" contype="0" conaffinity="0" group="2"/>
    </body>
    <!-- Looks along the knee axis (+y), 15 deg from above so that the two tendons (offset
         along the axis) do not hide each other; flexion is seen in the image plane. -->
    <camera name="side" pos="-0.05 -1.545 0.744" xyaxes="1 0 0 0 0.259 0.966" fovy="38"/>
    <camera name="oblique" pos="0.9 -1.1 0.9" xyaxes="0.77 0.64 0 -0.3 0.36 0.88" fovy="45"/>
  </worldbody>
</mujoco>
