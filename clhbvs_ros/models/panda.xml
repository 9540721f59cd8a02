<!--
  Franka Emika Panda for clhbvs_ros: one model for MuJoCo (simulation) and Pinocchio
  (pinocchio.buildModelFromMJCF, the controller's model).

  Kinematics: Franka's modified (Craig) Denavit-Hartenberg table. Body panda_link<i> is
  the modified-DH frame i: pos = [a_(i-1), -d_i sin(alpha_(i-1)), d_i cos(alpha_(i-1))],
  quat = Rot_x(alpha_(i-1)), joint about the body z axis. panda_link8 is the flange
  (d = 0.107 m along the last z axis).
  Dynamics: link masses, centres of mass and barycentric inertias (axes parallel to the
  link frame) identified by Gaz et al., IEEE RA-L 4(4), 2019 (the seed paper's ref [40]).
  The Franka Hand is a rigid load on the flange (Franka's published mass, CoM and
  inertia, expressed in the flange frame).
  No joint damping, armature or friction (the paper's simulation). Joint limits and
  torque limits from Franka's datasheet; geometry is simple capsules, without contacts.

  Camera: site camera_color_optical_frame is the OpenCV optical frame (x right, y down,
  z forward) at flange_T_camera of the paper scenario (config/scenarios/paper.yaml);
  camera camera_color is the same frame turned by pi about x (MuJoCo cameras look along
  -z, y up), with the paper's K (612, 612, 322, 234) at 640x480. Programs that load
  another scenario move both to that scenario's flange_T_camera.
-->
<mujoco model="panda_clhbvs">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler"/>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
    <geom contype="0" conaffinity="0" group="1" rgba="0.92 0.92 0.95 1"/>
  </default>
  <worldbody>
    <body name="panda_link0">
      <inertial pos="-0.041 0 0.05" mass="0.63" diaginertia="0.003 0.003 0.003"/>
      <geom type="cylinder" size="0.06 0.05" pos="0 0 0.05"/>
      <body name="panda_link1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 0" mass="4.970684" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="panda_joint1" range="-2.8973 2.8973" actuatorfrcrange="-87.0 87.0"/>
        <geom type="sphere" size="0.055"/>
        <body name="panda_link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="panda_joint2" range="-1.7628 1.7628" actuatorfrcrange="-87.0 87.0"/>
          <geom type="capsule" size="0.045" fromto="0 0 0 0 -0.316 0"/>
          <body name="panda_link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="panda_joint3" range="-2.8973 2.8973" actuatorfrcrange="-87.0 87.0"/>
            <geom type="capsule" size="0.045" fromto="0 0 0 0.0825 0 0"/>
            <body name="panda_link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="panda_joint4" range="-3.0718 -0.0698" actuatorfrcrange="-87.0 87.0"/>
              <geom type="capsule" size="0.045" fromto="0 0 0 -0.0825 0.384 0"/>
              <body name="panda_link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="panda_joint5" range="-2.8973 2.8973" actuatorfrcrange="-12.0 12.0"/>
                <geom type="sphere" size="0.055"/>
                <body name="panda_link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="panda_joint6" range="-0.0175 3.7525" actuatorfrcrange="-12.0 12.0"/>
                  <geom type="capsule" size="0.045" fromto="0 0 0 0.088 0 0"/>
                  <body name="panda_link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="panda_joint7" range="-2.8973 2.8973" actuatorfrcrange="-12.0 12.0"/>
                    <geom type="capsule" size="0.045" fromto="0 0 0 0 0 0.107"/>
                    <body name="panda_link8" pos="0 0 0.107">
                      <body name="panda_hand">
                        <inertial pos="-0.01 0 0.03" mass="0.73" fullinertia="0.001 0.0025 0.0017 0 0 0"/>
                        <geom type="box" size="0.03 0.1 0.03" pos="0 0 0.04"/>
                      </body>
                      <site name="camera_color_optical_frame" pos="-0.006138 -0.042151 0.08562" quat="0.932290352155086 0.011733968139878119 -0.006680033538595119 0.3614586980861873" size="0.01"/>
                      <camera name="camera_color" pos="-0.006138 -0.042151 0.08562" quat="-0.011733968139878119 0.932290352155086 0.3614586980861873 0.006680033538595119" resolution="640 480" focalpixel="612.0 612.0" principalpixel="-2.5 5.5" sensorsize="0.00384 0.00288"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="panda_joint1_motor" joint="panda_joint1" ctrlrange="-87.0 87.0"/>
    <motor name="panda_joint2_motor" joint="panda_joint2" ctrlrange="-87.0 87.0"/>
    <motor name="panda_joint3_motor" joint="panda_joint3" ctrlrange="-87.0 87.0"/>
    <motor name="panda_joint4_motor" joint="panda_joint4" ctrlrange="-87.0 87.0"/>
    <motor name="panda_joint5_motor" joint="panda_joint5" ctrlrange="-12.0 12.0"/>
    <motor name="panda_joint6_motor" joint="panda_joint6" ctrlrange="-12.0 12.0"/>
    <motor name="panda_joint7_motor" joint="panda_joint7" ctrlrange="-12.0 12.0"/>
  </actuator>
</mujoco>
