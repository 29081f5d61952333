<?xml version="1.0"?>
<package format="2">
  <name>tpgp_models</name>
  <version>0.1.0</version>
  <description>Scene models of the tpgp re-shelving task: table, shelf, milk carton, tags.</description>
  <maintainer email="tpgp@localhost">tpgp</maintainer>
  <license>BSD-3-Clause</license>
</package>
