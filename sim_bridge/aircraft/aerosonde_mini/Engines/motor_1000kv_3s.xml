<?xml version="1.0"?>
<!--
  Generic 1000 RPM/V brushless outrunner on a 3S LiPo (12.6 V full charge), the usual class of
  motor for a 2-3 kg, 2 m electric trainer. Values are datasheet-typical, not one product:
  Kv 1000 RPM/V, winding resistance 0.10 ohm, no-load current 0.5 A.
  JSBSim FGBrushLessDCMotor: V = maxvolts * throttle; I = (V - RPM/Kv) / R;
  torque = (I - I0) / Kv (Drela's first-order motor model).
-->
<brushless_dc_motor name="motor_1000kv_3s">
  <velocityconstant> 1000 </velocityconstant>
  <coilresistance unit="OHMS"> 0.10 </coilresistance>
  <noloadcurrent unit="AMPERES"> 0.5 </noloadcurrent>
  <maxvolts unit="VOLTS"> 12.6 </maxvolts>
</brushless_dc_motor>
