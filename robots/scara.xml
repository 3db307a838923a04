<?xml version="1.0" encoding="utf-8"?>
<!-- 4-axis SCARA (R R P R). Modified (Craig) D-H: T_i = Tx(a) Rx(alpha) Rz(theta) Tz(d),
     where a and alpha of row i describe the link before joint i. Lengths in millimetres. -->
<robot name="scara" format="1">
  <description>Four-axis SCARA (R R P R) of the 650 mm reach class: shoulder, elbow, quill
    (vertical stroke) and wrist roll.</description>
  <source>Datasheet-like values of a 650 mm SCARA class (e.g. Epson G6-65x): first arm 300 mm,
    second arm 350 mm, J1 +-152 deg, J2 +-147.5 deg, J3 stroke 200 mm, J4 +-360 deg; speeds
    J1/J2 375 deg/s, J3 1.1 m/s, J4 1800 deg/s. Frame 0 is on the mounting face at the J1 axis,
    z up, 400 mm below the arm plane. The tool point is the quill's flange face, 50 mm below the
    wrist frame.</source>
  <kinematics convention="modified" angle="deg" length="mm">
    <joint name="shoulder" type="revolute" theta="0" d="400" a="0" alpha="0"
           min="-152" max="152" velocity="375"/>
    <joint name="elbow" type="revolute" theta="0" d="0" a="300" alpha="0"
           min="-147.5" max="147.5" velocity="375"/>
    <!-- alpha = 180 turns z down: the quill extends downwards as q grows. -->
    <joint name="quill" type="prismatic" theta="0" d="0" a="350" alpha="180"
           min="0" max="200" velocity="1100"/>
    <joint name="wrist" type="revolute" theta="0" d="0" a="0" alpha="0"
           min="-360" max="360" velocity="1800"/>
    <tool xyz="0 0 50" rpy="0 0 0"/>
  </kinematics>
</robot>
