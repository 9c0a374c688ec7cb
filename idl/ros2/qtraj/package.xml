<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>qtraj</name>
  <version>0.2.0</version>
  <description>The qtraj DDS contract (protocol version 2) as ROS 2 messages: the same types as
    idl/qtraj.idl, so a ROS 2 node talks to qtraj-server without a bridge.</description>
  <maintainer email="qtraj@localhost">qtraj</maintainer>
  <license>see the qtraj repository</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
