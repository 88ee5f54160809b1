<?xml version="1.0"?>
<!-- Offline model package: Parser.package_map().AddPackageXml("models/package.xml") makes
     package://kgrl_drake_models/... resolve without network access. -->
<package format="2">
  <name>kgrl_drake_models</name>
  <version>0.1.0</version>
  <description>Models for kgrl_drake: a 7-DoF iiwa14-class arm with primitive geometry, a BNC plug and a BNC jack on a task board, and the planar narrow-passage world.</description>
  <maintainer email="kgrl-drake@example.org">kgrl_drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
