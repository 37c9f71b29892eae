<?xml version='1.0' encoding='UTF-8'?>
<!-- gear_dynamics: DTE at full rate, mesh force, impact state, speed and torque, DTE order
     amplitudes (order_amplitudes: one entry per order, and A; diagnostics under /diagnostics).
     File > Load layout, then open a recording (MCAP) or start the ROS 2 Topic Subscriber. -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="gear_dynamics">
   <Container>
    <DockSplitter count="5" orientation="-" sizes="0.26;0.2;0.14;0.2;0.2">
     <DockArea name="DTE (m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dte_full/vector/x" color="#1f77b4"/>
       <curve name="/dte/data" color="#d62728"/>
       <curve name="/dte_peak_to_peak/data" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="mesh force (N)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/mesh_force/wrench/force/x" color="#1f77b4"/>
       <curve name="/mesh_force/wrench/force/y" color="#ff7f0e"/>
       <curve name="/mesh_force/wrench/force/z" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="impact state (0 none, 1 single, 2 double)">
      <plot mode="TimeSeries" style="Steps" flip_x="false" flip_y="false">
       <range left="0" right="1" top="2.2" bottom="-0.2"/>
       <limitY/>
       <curve name="/impact_state/data" color="#9467bd"/>
      </plot>
     </DockArea>
     <DockArea name="pinion speed (rad/s), torque (N*m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/joint_states/pinion/velocity" color="#17becf"/>
       <curve name="/joint_states/pinion/effort" color="#bcbd22"/>
      </plot>
     </DockArea>
     <DockArea name="DTE order amplitudes and A (m)">
      <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
       <range left="0" right="1" top="1" bottom="0"/>
       <limitY/>
       <curve name="/order_amplitudes/order_1/position" color="#1f77b4"/>
       <curve name="/order_amplitudes/order_2/position" color="#ff7f0e"/>
       <curve name="/order_amplitudes/order_3/position" color="#2ca02c"/>
       <curve name="/order_amplitudes/order_4/position" color="#d62728"/>
       <curve name="/order_amplitudes/order_5/position" color="#9467bd"/>
       <curve name="/order_amplitudes/A/position" color="#000000"/>
      </plot>
     </DockArea>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad MCAP"/>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <selected_topics>
    <topic name="/dte_full"/>
    <topic name="/dte"/>
    <topic name="/dte_peak_to_peak"/>
    <topic name="/mesh_force"/>
    <topic name="/impact_state"/>
    <topic name="/joint_states"/>
    <topic name="/order_amplitudes"/>
    <topic name="/diagnostics"/>
   </selected_topics>
  </plugin>
 </Plugins>
</root>
