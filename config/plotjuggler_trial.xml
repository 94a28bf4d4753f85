<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout of a trial bag (hydro_backstepping): File > Load layout, then load the
     bag's metadata.yaml (or its .mcap) with the ROS 2 bags loader.  The controller/status
     fields appear under their names (custom series of /controller/status/data[i]); the
     pressures as the model's gauge pressures beside the supply and tank pressures of
     config/default.yaml (the topics carry absolute pressure: ambient_pressure above). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="trial" containers="1">
   <Container>
    <DockSplitter orientation="|" sizes="0.5;0.5" count="2">
     <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
      <DockArea name="position">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="reference_position"/>
        <curve color="#d62728" name="/cylinder/position/cylinder/position"/>
        <curve color="#2ca02c" name="estimated_position"/>
       </plot>
      </DockArea>
      <DockArea name="tracking error">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="tracking_error"/>
       </plot>
      </DockArea>
      <DockArea name="pressures">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="piston_pressure"/>
        <curve color="#d62728" name="rod_pressure"/>
        <curve color="#2ca02c" name="supply_pressure"/>
        <curve color="#ff7f0e" name="tank_pressure"/>
       </plot>
      </DockArea>
      <DockArea name="spool">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="/spool/position/spool/position"/>
       </plot>
      </DockArea>
     </DockSplitter>
     <DockSplitter orientation="-" sizes="0.333333;0.333333;0.333333" count="3">
      <DockArea name="force">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="law_force"/>
        <curve color="#d62728" name="force"/>
        <curve color="#2ca02c" name="/solenoid/force_command/data"/>
       </plot>
      </DockArea>
      <DockArea name="current">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="/solenoid/current/data"/>
       </plot>
      </DockArea>
      <DockArea name="loop timing">
       <plot style="Lines" mode="TimeSeries" flip_x="false" flip_y="false">
        <range left="0" right="1" bottom="0" top="1"/>
        <limitY/>
        <curve color="#1f77b4" name="period"/>
        <curve color="#d62728" name="compute_time"/>
        <curve color="#2ca02c" name="sensor_latency"/>
       </plot>
      </DockArea>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad ROS2 bags">
   <use_header_stamp value="false"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics value="/controller/status;/cylinder/position;/spool/position;/cylinder/piston_pressure;/cylinder/rod_pressure;/solenoid/force_command;/solenoid/current"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations>
  <snippet name="reference_position">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[1]</linked_source>
  </snippet>
  <snippet name="estimated_position">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[4]</linked_source>
  </snippet>
  <snippet name="tracking_error">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[7]</linked_source>
  </snippet>
  <snippet name="piston_pressure">
   <global></global>
   <function>return value - 101325.0</function>
   <linked_source>/cylinder/piston_pressure/fluid_pressure</linked_source>
  </snippet>
  <snippet name="rod_pressure">
   <global></global>
   <function>return value - 101325.0</function>
   <linked_source>/cylinder/rod_pressure/fluid_pressure</linked_source>
  </snippet>
  <snippet name="supply_pressure">
   <global></global>
   <function>return 7171000.0</function>
   <linked_source>/cylinder/piston_pressure/fluid_pressure</linked_source>
  </snippet>
  <snippet name="tank_pressure">
   <global></global>
   <function>return 0.0</function>
   <linked_source>/cylinder/piston_pressure/fluid_pressure</linked_source>
  </snippet>
  <snippet name="law_force">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[16]</linked_source>
  </snippet>
  <snippet name="force">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[17]</linked_source>
  </snippet>
  <snippet name="period">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[19]</linked_source>
  </snippet>
  <snippet name="compute_time">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[20]</linked_source>
  </snippet>
  <snippet name="sensor_latency">
   <global></global>
   <function>return value</function>
   <linked_source>/controller/status/data[21]</linked_source>
  </snippet>
 </customMathEquations>
 <snippets/>
</root>
