<?xml version="1.0"?>
<package format="2">
  <name>lwr_safety_models</name>
  <version>0.1.0</version>
  <description>KUKA/DLR lightweight arm (LWR4) model for lwr_safety; provenance in README.md.</description>
  <maintainer email="lwr_safety@example.invalid">lwr_safety developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
