<?xml version="1.0" encoding="utf-8"?>
<OspSystemStructure xmlns="http://opensimulationplatform.com/MSMI/OSPSystemStructure" version="0.1">
  <StartTime>0.0</StartTime>
  <BaseStepSize>0.05</BaseStepSize>
  <Algorithm>fixedStep</Algorithm>
  <Simulators>
    <Simulator name="vessel" source="vessel.fmu" stepSize="0.05">
      <InitialValues>
        <InitialValue variable="sea.hs">
          <Real value="2.5" />
        </InitialValue>
        <InitialValue variable="sea.tp">
          <Real value="9" />
        </InitialValue>
        <InitialValue variable="sea.heading">
          <Real value="2.6179938779914944" />
        </InitialValue>
        <InitialValue variable="sea.seed">
          <Integer value="1" />
        </InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="plant" source="plant.fmu" stepSize="0.05">
      <InitialValues>
        <InitialValue variable="vessel.source">
          <String value="inputs" />
        </InitialValue>
        <InitialValue variable="start">
          <String value="tip+winch" />
        </InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="controller" source="controller.fmu" stepSize="0.05">
      <InitialValues>
        <InitialValue variable="compensation">
          <String value="tip+winch" />
        </InitialValue>
        <InitialValue variable="solver">
          <String value="dls" />
        </InitialValue>
      </InitialValues>
    </Simulator>
    <Simulator name="input" source="input.fmu" stepSize="0.05">
      <InitialValues>
        <InitialValue variable="path">
          <String value="neutral" />
        </InitialValue>
      </InitialValues>
    </Simulator>
  </Simulators>
  <Connections>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.surge" />
      <Variable simulator="plant" name="vessel.surge" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.surge_rate" />
      <Variable simulator="plant" name="vessel.surge_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.surge_acc" />
      <Variable simulator="plant" name="vessel.surge_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.sway" />
      <Variable simulator="plant" name="vessel.sway" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.sway_rate" />
      <Variable simulator="plant" name="vessel.sway_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.sway_acc" />
      <Variable simulator="plant" name="vessel.sway_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.heave" />
      <Variable simulator="plant" name="vessel.heave" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.heave_rate" />
      <Variable simulator="plant" name="vessel.heave_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.heave_acc" />
      <Variable simulator="plant" name="vessel.heave_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.roll" />
      <Variable simulator="plant" name="vessel.roll" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.roll_rate" />
      <Variable simulator="plant" name="vessel.roll_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.roll_acc" />
      <Variable simulator="plant" name="vessel.roll_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.pitch" />
      <Variable simulator="plant" name="vessel.pitch" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.pitch_rate" />
      <Variable simulator="plant" name="vessel.pitch_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.pitch_acc" />
      <Variable simulator="plant" name="vessel.pitch_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.yaw" />
      <Variable simulator="plant" name="vessel.yaw" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.yaw_rate" />
      <Variable simulator="plant" name="vessel.yaw_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="vessel" name="vessel.yaw_acc" />
      <Variable simulator="plant" name="vessel.yaw_acc" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.q_cmd[1]" />
      <Variable simulator="plant" name="arm.q_cmd[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.qdot_cmd[1]" />
      <Variable simulator="plant" name="arm.qdot_cmd[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.q_cmd[2]" />
      <Variable simulator="plant" name="arm.q_cmd[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.qdot_cmd[2]" />
      <Variable simulator="plant" name="arm.qdot_cmd[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.q_cmd[3]" />
      <Variable simulator="plant" name="arm.q_cmd[3]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.qdot_cmd[3]" />
      <Variable simulator="plant" name="arm.qdot_cmd[3]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.q_cmd[4]" />
      <Variable simulator="plant" name="arm.q_cmd[4]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="arm.qdot_cmd[4]" />
      <Variable simulator="plant" name="arm.qdot_cmd[4]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="sub.q_cmd[1]" />
      <Variable simulator="plant" name="sub.q_cmd[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="sub.qdot_cmd[1]" />
      <Variable simulator="plant" name="sub.qdot_cmd[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="controller" name="cmd.active" />
      <Variable simulator="plant" name="cmd.active" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="arm.q[1]" />
      <Variable simulator="controller" name="arm.q[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="arm.q[2]" />
      <Variable simulator="controller" name="arm.q[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="arm.q[3]" />
      <Variable simulator="controller" name="arm.q[3]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="arm.q[4]" />
      <Variable simulator="controller" name="arm.q[4]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="sub.q[1]" />
      <Variable simulator="controller" name="sub.q[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="hook.swing[1]" />
      <Variable simulator="controller" name="hook.swing[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="hook.swing_rate[1]" />
      <Variable simulator="controller" name="hook.swing_rate[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="hook.swing[2]" />
      <Variable simulator="controller" name="hook.swing[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="hook.swing_rate[2]" />
      <Variable simulator="controller" name="hook.swing_rate[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.t" />
      <Variable simulator="controller" name="mru.t" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.surge" />
      <Variable simulator="controller" name="mru.surge" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.surge_rate" />
      <Variable simulator="controller" name="mru.surge_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.sway" />
      <Variable simulator="controller" name="mru.sway" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.sway_rate" />
      <Variable simulator="controller" name="mru.sway_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.heave" />
      <Variable simulator="controller" name="mru.heave" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.heave_rate" />
      <Variable simulator="controller" name="mru.heave_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.roll" />
      <Variable simulator="controller" name="mru.roll" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.roll_rate" />
      <Variable simulator="controller" name="mru.roll_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.pitch" />
      <Variable simulator="controller" name="mru.pitch" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.pitch_rate" />
      <Variable simulator="controller" name="mru.pitch_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.yaw" />
      <Variable simulator="controller" name="mru.yaw" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="plant" name="mru.yaw_rate" />
      <Variable simulator="controller" name="mru.yaw_rate" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[1]" />
      <Variable simulator="controller" name="input.axis[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[2]" />
      <Variable simulator="controller" name="input.axis[2]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[3]" />
      <Variable simulator="controller" name="input.axis[3]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[4]" />
      <Variable simulator="controller" name="input.axis[4]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[5]" />
      <Variable simulator="controller" name="input.axis[5]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.axis[6]" />
      <Variable simulator="controller" name="input.axis[6]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.button[1]" />
      <Variable simulator="controller" name="input.button[1]" />
    </VariableConnection>
    <VariableConnection>
      <Variable simulator="input" name="input.button[2]" />
      <Variable simulator="controller" name="input.button[2]" />
    </VariableConnection>
  </Connections>
</OspSystemStructure>
