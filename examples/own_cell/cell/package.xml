<?xml version="1.0"?>
<!-- A user's own model package: its folder holds this cell's model files. The scenario lists
     this file under `packages:`, which makes package://my_cell/... resolve to this folder. -->
<package format="2">
  <name>my_cell</name>
  <version>0.1.0</version>
  <description>Models of one user's workcell beside the cowlift_drake scenario that uses them.</description>
  <maintainer email="cell@example.org">Cell integrator</maintainer>
  <license>BSD-3-Clause</license>
</package>
