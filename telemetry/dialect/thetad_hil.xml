<?xml version="1.0"?>
<!-- thetad's HIL dialect: the frames and commands of a HIL run at full precision (float64),
     one message per vehicle, beside the two standard messages the link's session needs
     (HEARTBEAT and STATUSTEXT, their standard definitions: the same CRC extras, so a standard
     ground station reads them). Generated into thetad_hil.py by generate.py (pymavlink's
     mavgen); tests/test_mavlink_dialect.py checks the committed module is what it makes. -->
<mavlink>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="MAV_TYPE">
      <entry value="0" name="MAV_TYPE_GENERIC"><description>Generic micro air vehicle</description></entry>
    </enum>
    <enum name="MAV_AUTOPILOT">
      <entry value="0" name="MAV_AUTOPILOT_GENERIC"><description>Generic autopilot</description></entry>
    </enum>
    <enum name="MAV_MODE_FLAG" bitmask="true">
      <entry value="32" name="MAV_MODE_FLAG_HIL_ENABLED"><description>Hardware in the loop simulation</description></entry>
    </enum>
    <enum name="MAV_STATE">
      <entry value="4" name="MAV_STATE_ACTIVE"><description>System is active</description></entry>
      <entry value="7" name="MAV_STATE_POWEROFF"><description>System is powering off</description></entry>
      <entry value="8" name="MAV_STATE_FLIGHT_TERMINATION"><description>Flight termination</description></entry>
    </enum>
    <enum name="MAV_SEVERITY">
      <entry value="2" name="MAV_SEVERITY_CRITICAL"><description>Action must be taken immediately</description></entry>
    </enum>
    <enum name="THETAD_WIRE">
      <description>What a HIL link carries (a HEARTBEAT's custom_mode: both sides must agree).</description>
      <entry value="0" name="THETAD_WIRE_FLOAT32"><description>Standard ODOMETRY and HIL_ACTUATOR_CONTROLS, float32</description></entry>
      <entry value="1" name="THETAD_WIRE_FLOAT64"><description>THETAD_STATE and THETAD_COMMAND, float64</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="0" name="HEARTBEAT">
      <description>A system is present and responding (the standard message).</description>
      <field type="uint8_t" name="type" enum="MAV_TYPE">Vehicle or component type.</field>
      <field type="uint8_t" name="autopilot" enum="MAV_AUTOPILOT">Autopilot type.</field>
      <field type="uint8_t" name="base_mode" enum="MAV_MODE_FLAG">System mode bitmap.</field>
      <field type="uint32_t" name="custom_mode">Autopilot-specific flags (thetad: its THETAD_WIRE).</field>
      <field type="uint8_t" name="system_status" enum="MAV_STATE">System status flag.</field>
      <field type="uint8_t_mavlink_version" name="mavlink_version">MAVLink version.</field>
    </message>
    <message id="253" name="STATUSTEXT">
      <description>Status text (the standard message; thetad: an abort's reason).</description>
      <field type="uint8_t" name="severity" enum="MAV_SEVERITY">Severity of status.</field>
      <field type="char[50]" name="text">Status text, without null termination, UTF-8.</field>
    </message>
    <message id="55000" name="THETAD_STATE">
      <description>One vehicle's sensor frame of one cycle, truth to flight, at full precision.</description>
      <field type="uint64_t" name="time_usec" units="us">Cycle time.</field>
      <field type="double" name="schedule">The gain-schedule value of a plant scheduled on a state variable (the RLV's downrange, ft); NaN when none.</field>
      <field type="double[16]" name="values">The measured vector, in the plant's order; its first count entries are used.</field>
      <field type="uint32_t" name="cycle">Cycle number.</field>
      <field type="uint8_t" name="vehicle">Vehicle index (0: a one-vehicle run; a formation's in its order).</field>
      <field type="uint8_t" name="count">Entries of values used.</field>
      <field type="uint8_t" name="valid">1: a valid frame, 0: invalid (the sensor says so).</field>
    </message>
    <message id="55001" name="THETAD_COMMAND">
      <description>One vehicle's command answering a THETAD_STATE, flight to truth, at full precision.</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the state it answers.</field>
      <field type="double[8]" name="controls">The command, in physical units; its first count entries are used.</field>
      <field type="uint8_t" name="vehicle">Vehicle index, as the state's.</field>
      <field type="uint8_t" name="count">Entries of controls used.</field>
    </message>
  </messages>
</mavlink>
