<?xml version="1.0"?>
<package format="2">
  <name>geometry_msgs</name>
  <version>0.0.0</version>
  <description>Copy of the geometry_msgs definitions the Sawyer bridge uses.</description>
  <maintainer email="none@example.invalid">lfd</maintainer>
  <license>BSD / Apache-2.0</license>
</package>
