<?xml version="1.0" encoding="utf-8"?>
<!-- KUKA youBot arm, 5 revolute joints. Standard D-H: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha). -->
<robot name="youbot" format="1">
  <description>KUKA youBot 5-DOF arm; q = 0 is the upright "candle" pose.</description>
  <source>KUKA youBot Arm datasheet and the youBot store's D-H table: a1 = 0.033 m,
    a2 = 0.155 m, a3 = 0.135 m, d1 = 0.147 m, d5 = 0.2175 m; joint ranges +-169, -65/+90,
    -151/+146, +-102.5, +-167.5 deg about the candle pose; joint speed 90 deg/s. Frame 0 lies on
    the arm's mounting face (the top of the base plate) on the joint-1 axis, z up, so d1 = 0.147 m
    is the height of the joint-2 axis above that face. The tool point is the centre between the
    gripper's fingertips, d5 = 0.2175 m beyond the wrist (joint-4) axis along joint 5.</source>
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="arm_joint_1" type="revolute" theta="0" d="0.147" a="0.033" alpha="90"
           min="-169" max="169" velocity="90"/>
    <joint name="arm_joint_2" type="revolute" theta="90" d="0" a="0.155" alpha="0"
           min="-65" max="90" velocity="90"/>
    <joint name="arm_joint_3" type="revolute" theta="0" d="0" a="0.135" alpha="0"
           min="-151" max="146" velocity="90"/>
    <joint name="arm_joint_4" type="revolute" theta="90" d="0" a="0" alpha="90"
           min="-102.5" max="102.5" velocity="90"/>
    <joint name="arm_joint_5" type="revolute" theta="0" d="0.2175" a="0" alpha="0"
           min="-167.5" max="167.5" velocity="90"/>
  </kinematics>
</robot>
