<?xml version="1.0"?>
<package format="2">
  <name>uamp_models</name>
  <version>0.1.0</version>
  <description>
    Offline robot models for uamp-drake: a UR5e arm built from its public DH table, a flat-pad
    parallel gripper whose tip frame is the action models' gripper frame G, and a table.
  </description>
  <maintainer email="uamp@example.com">uamp-drake</maintainer>
  <license>MIT</license>
</package>
