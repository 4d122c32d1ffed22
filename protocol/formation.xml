<?xml version="1.0"?>
<mavlink>
  <!-- formation-gcs dialect: common.xml plus the messages of semi-centralized formation control. -->
  <!-- Message ids 54000-54099 (inside 54000-59999, unallocated in the MAVLink registry's all.xml). -->
  <!-- common.xml, standard.xml and minimal.xml next to this file are verbatim copies of the ones -->
  <!-- shipped with pymavlink; regenerate with `python -m protocol.regenerate`.                 -->
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <enums>
    <enum name="FORMATION_STATE_FLAGS" bitmask="true">
      <description>Status bits a vehicle reports in FORMATION_STATE.flags.</description>
      <entry value="1" name="FORMATION_STATE_FLAGS_HAS_GOAL">
        <description>The vehicle holds a goal for FORMATION_STATE.phase (from FORMATION_FOLLOW or SET_POSITION_TARGET_LOCAL_NED).</description>
      </entry>
      <entry value="2" name="FORMATION_STATE_FLAGS_SETTLED">
        <description>The decision for this slot found the vehicle in the innermost ring of the polar partition around its goal: it stops (v = 0).</description>
      </entry>
      <entry value="4" name="FORMATION_STATE_FLAGS_WAITING">
        <description>No safe region was free: the vehicle decided to wait this slot instead of moving.</description>
      </entry>
      <entry value="8" name="FORMATION_STATE_FLAGS_REFERENCE_STALE">
        <description>Leader mode: no fresh state of the reference vehicle had arrived when the move was decided. A state up to the rule's stale limit old gave the goal from its position; an older one, or none, gave no goal and the vehicle waited.</description>
      </entry>
      <entry value="16" name="FORMATION_STATE_FLAGS_PENDING">
        <description>No move is decided for this slot yet (next_x, next_y equal x, y): sent when the vehicle starts and when its goal changes, before its next decision.</description>
      </entry>
      <entry value="32" name="FORMATION_STATE_FLAGS_FAILSAFE">
        <description>The vehicle holds its position in failsafe (next_x, next_y equal x, y): no frame from a ground station came for its GCS timeout, or, with a goal from SET_POSITION_TARGET_LOCAL_NED, no setpoint for its setpoint timeout. It resumes with its next order; without a ground station it lands (disarms) after a further delay. Announced by STATUSTEXT.</description>
      </entry>
      <entry value="64" name="FORMATION_STATE_FLAGS_PAUSED">
        <description>The vehicle holds its position because its ground station paused it (MAV_CMD_DO_PAUSE_CONTINUE with param1 0; next_x, next_y equal x, y). Orders still change its goal, but it moves again only on MAV_CMD_DO_PAUSE_CONTINUE with param1 1.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="54000" name="FORMATION_FOLLOW">
      <description>Goal of one vehicle for a formation phase (GCS to vehicle). The goal is the reference vehicle's current position plus the offset, in the shared local frame (x north, y east, as SET_POSITION_TARGET_LOCAL_NED); in leader mode it moves with the reference. With reference_system 0 there is no reference and the goal is the fixed local position (offset_x, offset_y), the phase-tagged equivalent of a position-only SET_POSITION_TARGET_LOCAL_NED. A newer phase replaces the goal; a goal of an older phase than the vehicle's current goal is ignored.</description>
      <field type="uint8_t" name="target_system">System ID of the vehicle this goal is for.</field>
      <field type="uint8_t" name="target_component">Component ID of the vehicle (0 for all components).</field>
      <field type="uint16_t" name="phase">Formation phase this goal belongs to; the GCS increments it for every new formation or conversion (0 is reserved for no phase).</field>
      <field type="uint8_t" name="reference_system">System ID of the reference vehicle whose position plus the offset is the goal; 0 for no reference (the offset is an absolute local position).</field>
      <field type="float" name="offset_x" units="m">Goal offset from the reference vehicle along local x (absolute local x if reference_system is 0).</field>
      <field type="float" name="offset_y" units="m">Goal offset from the reference vehicle along local y (absolute local y if reference_system is 0).</field>
      <extensions/>
      <field type="uint8_t" name="reference_network">Network of the reference vehicle, where a ground station serves several MAVLink networks (one UDP endpoint each): the reference is system reference_system of that network. 0 for the first network, the only one of a swarm of up to 250.</field>
    </message>
    <message id="54001" name="FORMATION_TICK">
      <description>Time-slot tick of the synchronizer (the GCS, in lockstep) to all vehicles: on tick k each vehicle decides its move for slot k from the FORMATION_STATE frames relayed to it since the previous tick, moves, and answers with FORMATION_STATE for slot k. A repeated tick is answered by repeating that state; the swarm advances in lockstep.</description>
      <field type="uint32_t" name="slot">Index k of the time slot that starts now; increases by one per tick.</field>
      <field type="uint16_t" name="phase">Formation phase the synchronizer is in (0 for no phase).</field>
    </message>
    <message id="54002" name="FORMATION_STATE">
      <description>State of one vehicle for a time slot (vehicle to GCS, once per slot, and again when its goal changes). The sender's network and system ID identify the vehicle. The GCS relays the frame's bytes unchanged (source system ID and signature kept, as a MAVLink router does) to the vehicles that sense this one: they take (next_x, next_y) as its position for their next decision.</description>
      <field type="uint32_t" name="slot">Time slot k this state belongs to: the vehicle is at (x, y) at the start of slot k.</field>
      <field type="uint16_t" name="phase">Phase of the FORMATION_FOLLOW goal the vehicle pursues (0 if none, or if its goal came from SET_POSITION_TARGET_LOCAL_NED); doubles as the acknowledgement of FORMATION_FOLLOW.</field>
      <field type="float" name="x" units="m">Position along local x at the start of slot k.</field>
      <field type="float" name="y" units="m">Position along local y at the start of slot k.</field>
      <field type="float" name="next_x" units="m">Position along local x at the start of slot k + 1: x plus the move decided for slot k (equal to x while PENDING or when not moving).</field>
      <field type="float" name="next_y" units="m">Position along local y at the start of slot k + 1: y plus the move decided for slot k (equal to y while PENDING or when not moving).</field>
      <field type="uint8_t" name="flags" enum="FORMATION_STATE_FLAGS" display="bitmask">Status bits.</field>
      <extensions/>
      <field type="uint8_t" name="network">Network of the sender, where a ground station serves several MAVLink networks and relays states between them: the vehicle is (network, source system ID). 0 for the first network, the only one of a swarm of up to 250.</field>
    </message>
    <message id="54003" name="FORMATION_CLOCK">
      <description>The pace of the real-time slot clock (GCS to all vehicles, with every GCS HEARTBEAT and at once when it changes): each vehicle decides its move every 1 / slot_rate seconds. A ground station that falls behind real time lowers the rate, and raises it again when it has room; the rule per slot is unchanged, so the swarm moves slower, never differently. Not sent in lockstep, where FORMATION_TICK paces the slots.</description>
      <field type="float" name="slot_rate" units="Hz">Real-time slots per second the swarm decides at.</field>
    </message>
  </messages>
</mavlink>
