<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>g2p_learner</name>
  <version>0.1.0</version>
  <description>G2P learner: motor babbling, per-leg inverse maps, refinement; MCAP recorder, replay and report.</description>
  <maintainer email="g2p@example.org">G2P maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>g2p_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- the learner node needs only g2p_msgs and g2p_common (in g2p_msgs); the in-process rig,
       the single-process stack, the sweeps and the oracle use the tasks, the plant and the tension PI -->
  <exec_depend>trajectory_gen</exec_depend>
  <exec_depend>quad_sim_driver</exec_depend>
  <exec_depend>quad_hw_bridge</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
