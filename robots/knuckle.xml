<?xml version="1.0" encoding="utf-8"?>
<!-- Knuckle boom crane at offshore scale. Standard D-H: T_i = Rz(theta) Tz(d) Tx(a) Rx(alpha). -->
<robot name="knuckle" format="1">
  <description>Offshore knuckle boom crane: slew, main boom, knuckle (jib), telescopic jib
    extension, and a winch whose rope hangs the hook from the jib tip.</description>
  <source>Representative dimensions and speeds of a 100-250 t offshore knuckle boom crane class
    (pedestal hinge 8 m above deck, 20 m main boom, 12 m knuckle jib with an 8 m telescopic
    extension, slew 6 deg/s, luffing 4-5 deg/s, telescope 0.5 m/s, winch 1 m/s) compiled from
    public manufacturer datasheets; not a specific model. Frame 0 is on the deck at the slew axis,
    z up. The tool point is the jib tip sheave. Accelerations: hydraulic offshore cranes ramp to full
    speed in about 2-3 s (slew, luffing, knuckle, telescope) and an active-heave-compensated winch
    in about 1 s; the same datasheet class, not a specific model. Jerk limits (docs/robot-format.md, not
    given here yet: see there why): derived, not cited, each joint reaching its acceleration limit in a
    stated rise time, 0.5 s for slew, luffing, knuckle and telescope and 0.25 s for the winch:
    jerk = 4.8, 4, 5 deg/s^3, 0.5 m/s^3 and 4 m/s^3. The mount puts the pedestal on
    the starboard side 15 m aft of midships of a ~90 m offshore vessel, deck 4 m above its centre
    of motion.</source>
  <!-- On a vessel: the base 15 m aft, 6 m to starboard, 4 m above the centre of motion (x forward,
       y to port, z up); the deck drawn 90 m x 20 m. -->
  <mount xyz="-15 -6 4" rpy="0 0 0" length="90" beam="20" deck="4"/>
  <kinematics convention="standard" angle="deg" length="m">
    <!-- slew: turns the king about the vertical pedestal axis; the boom hinge is 8 m up and
         1.5 m out. alpha = 90 turns z1 horizontal, the luffing axis. -->
    <joint name="slew" type="revolute" theta="0" d="8" a="1.5" alpha="90"
           min="-170" max="170" velocity="6" acceleration="2.4"/>
    <!-- home: the crane rests boom up (35 deg), jib folded down (-72 deg), telescope 6 m out, the hook on 5 m
         of rope 3.6 m above the deck: a knuckle crane's working posture, on the branch of its working point
         (the tip at home is 0.5 m from it), so start-up needs no branch change. -->
    <!-- main boom: q = 0 is horizontal, positive luffs up. -->
    <joint name="main_boom" type="revolute" theta="0" d="0" a="20" alpha="0"
           min="-20" max="80" velocity="4" acceleration="2" home="35"/>
    <!-- knuckle: alpha = -90 turns z3 along the jib so that the telescope can slide on it; the
         -90 offset makes q = 0 the jib in line with the boom, negative folds it down. -->
    <joint name="knuckle" type="revolute" theta="-90" d="0" a="0" alpha="-90"
           min="-150" max="15" velocity="5" acceleration="2.5" home="-72"/>
    <!-- telescopic jib: slides along z3; the jib's fixed 12 m length is the offset d. -->
    <joint name="telescope" type="prismatic" theta="0" d="12" a="0" alpha="0"
           min="0" max="8" velocity="0.5" acceleration="0.25" home="6"/>
  </kinematics>
  <!-- The winch sub-chain: the hook hangs with gravity from the jib tip (orientation="world");
       its frame is turned over (roll 180) so that the rope length pays out along -z. -->
  <end_effector name="winch" attach="tool" orientation="world">
    <base xyz="0 0 0" rpy="180 0 0"/>
    <joint name="rope" type="prismatic" theta="0" d="0" a="0" alpha="0"
           min="1" max="40" velocity="1" acceleration="1" home="5"/>
  </end_effector>
  <!-- Keep-out zones (docs/robot-format.md), in the vessel frame (x forward, y to port, z up from the centre
       of motion): rigid with the base, so fixed in the base frame at sea too.
       deck: the hull from its deck (4 m above the centre of motion) 8 m down, 90 m x 20 m; the boom and jib
         stay out of it, the hook may land loads on it (applies="arm").
       bridge: the forward superstructure (accommodation and wheelhouse), 14 m long from 28 m forward of
         midships to 3 m short of the bow, 16 m wide, 16 m above the deck. Its aft face is 43 m forward of the
         slew axis: 0.4 m beyond the jib's side at full telescope (tip 41.5 m out, jib radius 1.06 m), so the
         scripted demo (which stretches the jib forward to full reach) stays clear; a longer jib or a mount
         further forward would be stopped at it. -->
  <keepout name="deck" type="box" xyz="0 0 0" size="90 20 8" frame="vessel" applies="arm"/>
  <keepout name="bridge" type="box" xyz="35 0 12" size="14 16 16" frame="vessel"/>
</robot>
