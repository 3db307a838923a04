<?xml version="1.0" encoding="utf-8"?>
<!-- Universal Robots UR5e, 6 revolute joints. Standard D-H: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha). -->
<robot name="ur5e" format="1">
  <description>Universal Robots UR5e collaborative arm (5 kg payload, 850 mm reach); q = 0 is the
    maker's zero pose (upper arm and forearm stretched out horizontally along -x).</description>
  <source>D-H table: Universal Robots, "DH Parameters for calculations of kinematics and dynamics"
    (universal-robots.com support article, UR5e rows): d1 = 0.1625, a2 = -0.425, a3 = -0.3922,
    d4 = 0.1333, d5 = 0.0997, d6 = 0.0996 m; alpha1 = alpha4 = 90, alpha5 = -90 deg; all theta
    offsets 0. Limits and speeds: UR5e technical specifications (e-Series datasheet): working range
    +-360 deg and maximum speed 180 deg/s on every joint. Frame 0 is the maker's base frame (the
    mounting face, z up, on the joint-1 axis); the tool point is the tool flange (the maker's frame 6).</source>
  <kinematics convention="standard" angle="deg" length="m">
    <joint name="shoulder_pan" type="revolute" theta="0" d="0.1625" a="0" alpha="90"
           min="-360" max="360" velocity="180"/>
    <joint name="shoulder_lift" type="revolute" theta="0" d="0" a="-0.425" alpha="0"
           min="-360" max="360" velocity="180"/>
    <joint name="elbow" type="revolute" theta="0" d="0" a="-0.3922" alpha="0"
           min="-360" max="360" velocity="180"/>
    <joint name="wrist_1" type="revolute" theta="0" d="0.1333" a="0" alpha="90"
           min="-360" max="360" velocity="180"/>
    <joint name="wrist_2" type="revolute" theta="0" d="0.0997" a="0" alpha="-90"
           min="-360" max="360" velocity="180"/>
    <joint name="wrist_3" type="revolute" theta="0" d="0.0996" a="0" alpha="0"
           min="-360" max="360" velocity="180"/>
  </kinematics>
  <!-- Keep-out (docs/robot-format.md): the floor or table the arm stands on, the plane z = 0 of frame 0 (the
       base flange), free space above. -->
  <keepout name="floor" type="halfspace" xyz="0 0 0" normal="0 0 1"/>
</robot>
