<!-- A Lynxmotion AL5D-like arm holding a foam block, a tower of blocks, a table and a
     Kinect-like camera. The fingers hold the block's sides from its top down to
     a few millimetres above its bottom face, as a real gripper does, so a placed block rests on
     its bottom and no finger touches the tower's top. The tower's blocks are free foam bodies
     that a hit displaces. A template: server/robot/sim/world.py fills the placeholders from the
     settings (SimSettings). Joint zero (all servos at 1.5 ms): upper arm up, forearm level,
     wrist pointing down. -->
<mujoco model="al5d">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="$timestep" integrator="implicitfast"/>
  <visual>
    <global offwidth="$width" offheight="$height" fovy="$fovy"/>
    <quality shadowsize="0" offsamples="0"/>
    <map znear="0.05" zfar="40"/>
  </visual>
  <default>
    <joint armature="0.002" damping="0.01"/>
    <geom contype="1" conaffinity="2" friction="0.8 0.01 0.001"/>
    <default class="world">
      <geom contype="2" conaffinity="1"/>
    </default>
    <!-- Foam: high friction and a soft contact that does not bounce (10 ms time constant,
         critically damped; a tower of five sinks 0.4 mm under its weight); the held block and
         the tower's blocks. -->
    <default class="foam">
      <geom friction="1.0 0.02 0.002" solref="0.01 1" solimp="0.95 0.99 0.001"/>
    </default>
  </default>
  <worldbody>
    <light pos="0.3 -0.4 1.6" dir="-0.1 0.3 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <light pos="1.2 0.6 1.2" dir="-0.6 -0.3 -0.6" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <geom name="table" class="world" type="box" pos="0.2 0 -0.01" size="0.6 0.5 0.01"
          rgba="0.55 0.5 0.42 1"/>
    <geom name="back_wall" class="world" type="box" pos="-0.45 0 0.6" size="0.01 1.2 0.8"
          rgba="0.8 0.8 0.78 1" contype="0" conaffinity="0"/>
$tower
    <camera name="kinect" pos="$cam_pos" xyaxes="$cam_xyaxes" fovy="$fovy"/>
    <body name="turret" pos="0 0 0">
      <geom name="pedestal" type="cylinder" size="0.05 0.02" pos="0 0 0.02" rgba="0.1 0.1 0.1 1"
            contype="0" conaffinity="0"/>
      <joint name="base_yaw" type="hinge" axis="0 0 1" range="-1.4 1.4"/>
      <geom name="turret" type="cylinder" size="0.035 $half_base" pos="0 0 $half_base"
            rgba="0.15 0.15 0.15 1" mass="0.08" contype="0" conaffinity="0"/>
      <body name="upper" pos="0 0 $base">
        <joint name="shoulder" type="hinge" axis="0 1 0" range="-1.4 1.4"/>
        <geom name="upper" type="capsule" fromto="0 0 0 0 0 $upper" size="0.012"
              rgba="0.75 0.75 0.78 1" mass="0.05"/>
        <body name="fore" pos="0 0 $upper" euler="0 1.5707963267948966 0">
          <joint name="elbow" type="hinge" axis="0 1 0" range="-1.4 1.4"/>
          <geom name="fore" type="capsule" fromto="0 0 0 0 0 $fore" size="0.011"
                rgba="0.75 0.75 0.78 1" mass="0.04"/>
          <body name="wrist" pos="0 0 $fore" euler="0 1.5707963267948966 0">
            <joint name="wrist" type="hinge" axis="0 1 0" range="-1.4 1.4"/>
            <geom name="hand" type="box" pos="0 0 $hand_mid" size="0.018 0.012 $hand_half"
                  rgba="0.2 0.2 0.2 1" mass="0.03"/>
            <geom name="finger_l" type="box" pos="0 $finger_y $finger_mid"
                  size="0.006 0.004 $finger_half" rgba="0.25 0.25 0.25 1" mass="0.005"/>
            <geom name="finger_r" type="box" pos="0 -$finger_y $finger_mid"
                  size="0.006 0.004 $finger_half" rgba="0.25 0.25 0.25 1" mass="0.005"/>
            <site name="grip" pos="0 0 $grip" size="0.005"/>
          </body>
        </body>
      </body>
    </body>
    <body name="block" pos="$block_pos">
      <freejoint name="block"/>
      <geom name="block" class="foam" type="box" size="$half_edge $half_edge $half_edge"
            mass="$block_mass" rgba="$block_rgba"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="wrist" body2="block"/>
  </contact>
  <equality>
    <weld name="hold" body1="block" body2="wrist" solref="0.004 1"/>
  </equality>
  <actuator>
    <position name="base_yaw" joint="base_yaw" kp="$kp" kv="$kv" ctrlrange="-1.4 1.4"/>
    <position name="shoulder" joint="shoulder" kp="$kp" kv="$kv" ctrlrange="-1.4 1.4"/>
    <position name="elbow" joint="elbow" kp="$kp" kv="$kv" ctrlrange="-1.4 1.4"/>
    <position name="wrist" joint="wrist" kp="$kp" kv="$kv" ctrlrange="-1.4 1.4"/>
  </actuator>
</mujoco>
