<!--
  Unitree Go2 quadruped: a primitive-geometry MJCF written for leap (SPEC §12, §13).

  Figures and where they come from (no geometry or code is copied; numbers only):
  [M] MuJoCo Menagerie, unitree_go2/go2.xml (BSD-3-Clause), itself derived from Unitree's public URDF
      unitreerobotics/unitree_ros/robots/go2_description: link masses, inertial frames, joint origins,
      joint axes and ranges, motor torque limits, foot sphere radius and offset, collision box of the trunk.
  [U] Unitree Go2 product page (unitree.com/go2): ~15 kg with battery; hip/thigh peak torque 23.7 N·m,
      knee 45.43 N·m (same as [M]'s ctrlrange).
  [I] IsaacLab UNITREE_GO2_CFG (isaaclab_assets/robots/unitree.py): joint PD stiffness 25 N·m/rad, damping
      0.5 N·m·s/rad, standing pose hip 0 / thigh 0.8 (front) 1.0 (rear) / calf -1.5 rad.
  [J] mjlab velocity task (Go2) and IsaacLab locomotion velocity env: physics dt 0.005 s, decimation 4
      (policy at 50 Hz).
  Leg kinematics [M]: hip joint at (±0.1934, ±0.0465, 0) in the trunk frame; thigh joint 0.0955 m outboard
  of it (y); knee 0.213 m below the thigh joint; foot centre at (-0.002, 0, -0.213) in the calf frame;
  foot sphere radius 0.022 m. Total mass 6.921 + 4·(0.678 + 1.152 + 0.241352) = 15.206 kg [M], [U].

  Collision: the trunk box, a head sphere, hip cylinders, thigh boxes, calf capsules and foot spheres; the
  robot does not collide with itself (contype 2 / conaffinity 1; terrain contype 1 / conaffinity 2).
  Actuators: one position servo per joint, kp = 25, kv = 0.5 [I], force clamped to the motor limits [M], [U].
  Sites and sensors (touch, frame position/velocity, actuator force) feed rewards and the fall detector.
  The terrain (a height field) is added by leap.go2.model.build_model.
-->
<mujoco model="leap_go2">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="pyramidal" iterations="8" ls_iterations="8">
    <flag eulerdamp="disable"/>
  </option>
  <size memory="4M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
  </visual>

  <default>
    <default class="go2">
      <!-- margin 0: mujoco_warp 4.0's sphere-hfield contact distance is off by 3 x margin for a
           margin > 0, so GPU training and CPU evaluation agree only without one (docs/go2.md). -->
      <geom contype="2" conaffinity="1" condim="1" friction="0.6" margin="0"/>
      <joint axis="0 1 0" armature="0.01" damping="0.1"/>
      <position kp="25" kv="0.5" forcerange="-23.7 23.7"/>
      <site group="4" rgba="1 0 0 0.2"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-1.0472 1.0472"/>
        <position ctrlrange="-1.0472 1.0472"/>
      </default>
      <default class="front_hip">
        <joint range="-1.5708 3.4907"/>
        <position ctrlrange="-1.5708 3.4907"/>
      </default>
      <default class="back_hip">
        <joint range="-0.5236 4.5379"/>
        <position ctrlrange="-0.5236 4.5379"/>
      </default>
      <default class="knee">
        <joint range="-2.7227 -0.83776"/>
        <position ctrlrange="-2.7227 -0.83776" forcerange="-45.43 45.43"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.022" pos="-0.002 0 -0.213" condim="3" friction="0.8 0.02 0.01" priority="1"
              rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <body name="base" pos="0 0 0.3" childclass="go2">
      <camera name="track" pos="0 -1.8 0.5" xyaxes="1 0 0 0 0.3 1" mode="trackcom"/>
      <inertial pos="0.021112 0 -0.005366" quat="-0.000543471 0.713435 -0.00173769 0.700719" mass="6.921"
                diaginertia="0.107027 0.0980771 0.0244531"/>
      <freejoint name="root"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057" rgba="0.8 0.8 0.85 1"/>
      <geom name="head" type="sphere" size="0.047" pos="0.293 0 -0.06" rgba="0.2 0.2 0.2 1"/>
      <site name="imu" pos="-0.02557 0 0.04232"/>
      <site name="base_touch" type="box" pos="0.05 0 -0.02" size="0.3 0.07 0.1"/>

      <body name="FL_hip" pos="0.1934 0.0465 0">
        <inertial pos="-0.0054 0.00194 -0.000105" quat="0.497014 0.499245 0.505462 0.498237" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.08 0" zaxis="0 1 0" rgba="0.5 0.5 0.55 1"/>
        <body name="FL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FL_thigh_joint" class="front_hip"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065" rgba="0.5 0.5 0.55 1"/>
          <site name="FL_thigh_touch" type="box" pos="0 0 -0.1" size="0.04 0.03 0.1"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0.008 0 -0.005 0.012 0 -0.18" rgba="0.2 0.2 0.2 1"/>
            <geom name="FL_foot" class="foot"/>
            <site name="FL_foot" pos="-0.002 0 -0.213" type="sphere" size="0.032"/>
          </body>
        </body>
      </body>

      <body name="FR_hip" pos="0.1934 -0.0465 0">
        <inertial pos="-0.0054 -0.00194 -0.000105" quat="0.498237 0.505462 0.499245 0.497014" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.08 0" zaxis="0 1 0" rgba="0.5 0.5 0.55 1"/>
        <body name="FR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="FR_thigh_joint" class="front_hip"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065" rgba="0.5 0.5 0.55 1"/>
          <site name="FR_thigh_touch" type="box" pos="0 0 -0.1" size="0.04 0.03 0.1"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0.008 0 -0.005 0.012 0 -0.18" rgba="0.2 0.2 0.2 1"/>
            <geom name="FR_foot" class="foot"/>
            <site name="FR_foot" pos="-0.002 0 -0.213" type="sphere" size="0.032"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1934 0.0465 0">
        <inertial pos="0.0054 0.00194 -0.000105" quat="0.505462 0.498237 0.497014 0.499245" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 0.08 0" zaxis="0 1 0" rgba="0.5 0.5 0.55 1"/>
        <body name="RL_thigh" pos="0 0.0955 0">
          <inertial pos="-0.00374 -0.0223 -0.0327" quat="0.829533 0.0847635 -0.0200632 0.551623" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RL_thigh_joint" class="back_hip"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065" rgba="0.5 0.5 0.55 1"/>
          <site name="RL_thigh_touch" type="box" pos="0 0 -0.1" size="0.04 0.03 0.1"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 -0.000622121 -0.141417" quat="0.710672 0.00154099 -0.00450087 0.703508"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0.008 0 -0.005 0.012 0 -0.18" rgba="0.2 0.2 0.2 1"/>
            <geom name="RL_foot" class="foot"/>
            <site name="RL_foot" pos="-0.002 0 -0.213" type="sphere" size="0.032"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1934 -0.0465 0">
        <inertial pos="0.0054 -0.00194 -0.000105" quat="0.499245 0.497014 0.498237 0.505462" mass="0.678"
                  diaginertia="0.00088403 0.000596003 0.000479967"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom type="cylinder" size="0.046 0.02" pos="0 -0.08 0" zaxis="0 1 0" rgba="0.5 0.5 0.55 1"/>
        <body name="RR_thigh" pos="0 -0.0955 0">
          <inertial pos="-0.00374 0.0223 -0.0327" quat="0.551623 -0.0200632 0.0847635 0.829533" mass="1.152"
                    diaginertia="0.00594973 0.00584149 0.000878787"/>
          <joint name="RR_thigh_joint" class="back_hip"/>
          <geom type="box" size="0.017 0.01225 0.1065" pos="0 0 -0.1065" rgba="0.5 0.5 0.55 1"/>
          <site name="RR_thigh_touch" type="box" pos="0 0 -0.1" size="0.04 0.03 0.1"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00629595 0.000622121 -0.141417" quat="0.703508 -0.00450087 0.00154099 0.710672"
                      mass="0.241352" diaginertia="0.0014901 0.00146356 5.31397e-05"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom type="capsule" size="0.012" fromto="0.008 0 -0.005 0.012 0 -0.18" rgba="0.2 0.2 0.2 1"/>
            <geom name="RR_foot" class="foot"/>
            <site name="RR_foot" pos="-0.002 0 -0.213" type="sphere" size="0.032"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Order = joint order FL, FR, RL, RR × (hip, thigh, calf); targets in rad. -->
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="front_hip"/>
    <position name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="front_hip"/>
    <position name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="back_hip"/>
    <position name="RL_calf" joint="RL_calf_joint" class="knee"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="back_hip"/>
    <position name="RR_calf" joint="RR_calf_joint" class="knee"/>
  </actuator>

  <sensor>
    <touch name="FL_touch" site="FL_foot"/>
    <touch name="FR_touch" site="FR_foot"/>
    <touch name="RL_touch" site="RL_foot"/>
    <touch name="RR_touch" site="RR_foot"/>
    <touch name="base_touch" site="base_touch"/>
    <touch name="FL_thigh_touch" site="FL_thigh_touch"/>
    <touch name="FR_thigh_touch" site="FR_thigh_touch"/>
    <touch name="RL_thigh_touch" site="RL_thigh_touch"/>
    <touch name="RR_thigh_touch" site="RR_thigh_touch"/>
    <framepos name="FL_pos" objtype="site" objname="FL_foot"/>
    <framepos name="FR_pos" objtype="site" objname="FR_foot"/>
    <framepos name="RL_pos" objtype="site" objname="RL_foot"/>
    <framepos name="RR_pos" objtype="site" objname="RR_foot"/>
    <framelinvel name="FL_vel" objtype="site" objname="FL_foot"/>
    <framelinvel name="FR_vel" objtype="site" objname="FR_foot"/>
    <framelinvel name="RL_vel" objtype="site" objname="RL_foot"/>
    <framelinvel name="RR_vel" objtype="site" objname="RR_foot"/>
    <actuatorfrc name="FL_hip_frc" actuator="FL_hip"/>
    <actuatorfrc name="FL_thigh_frc" actuator="FL_thigh"/>
    <actuatorfrc name="FL_calf_frc" actuator="FL_calf"/>
    <actuatorfrc name="FR_hip_frc" actuator="FR_hip"/>
    <actuatorfrc name="FR_thigh_frc" actuator="FR_thigh"/>
    <actuatorfrc name="FR_calf_frc" actuator="FR_calf"/>
    <actuatorfrc name="RL_hip_frc" actuator="RL_hip"/>
    <actuatorfrc name="RL_thigh_frc" actuator="RL_thigh"/>
    <actuatorfrc name="RL_calf_frc" actuator="RL_calf"/>
    <actuatorfrc name="RR_hip_frc" actuator="RR_hip"/>
    <actuatorfrc name="RR_thigh_frc" actuator="RR_thigh"/>
    <actuatorfrc name="RR_calf_frc" actuator="RR_calf"/>
  </sensor>

  <keyframe>
    <!-- Standing pose [I]; base height puts the feet on z = 0 (computed from the leg kinematics, see
         leap.go2.model.STAND_HEIGHT). -->
    <key name="stand" qpos="0 0 0.335 1 0 0 0  0.0 0.8 -1.5  0.0 0.8 -1.5  0.0 1.0 -1.5  0.0 1.0 -1.5"
         ctrl="0.0 0.8 -1.5  0.0 0.8 -1.5  0.0 1.0 -1.5  0.0 1.0 -1.5"/>
  </keyframe>
</mujoco>
